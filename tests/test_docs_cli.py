"""``docs/cli.md`` documents every command and every option the command line accepts (read from
the parser itself, so that a new option cannot be left out)."""

import argparse
import re
from pathlib import Path

from capaman.cli import build_parser

CLI_DOC = Path(__file__).resolve().parent.parent / "docs" / "cli.md"


def options(parser: argparse.ArgumentParser) -> list[str]:
    return [s for action in parser._actions for s in action.option_strings if s not in ("-h", "--help")]


def commands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    return {
        name: sub
        for action in parser._actions
        if isinstance(action, argparse._SubParsersAction)
        for name, sub in action.choices.items()
    }


def undocumented(parser: argparse.ArgumentParser, text: str) -> list[str]:
    """The commands and options of ``parser`` that ``text`` never names (an option as a whole
    word: ``--T`` is not found in ``--Test``)."""
    named = lambda word: re.search(re.escape(word) + r"(?![\w-])", text) is not None  # noqa: E731
    missing = [f"capaman {o}" for o in options(parser) if not named(o)]
    for name, sub in commands(parser).items():
        if not named(f"capaman {name}") and not named(f"`{name}`"):
            missing.append(f"the command {name}")
        missing += [f"capaman {name} {o}" for o in options(sub) if not named(o)]
    return missing


def test_every_command_and_option_is_documented():
    parser = build_parser()
    assert len(commands(parser)) >= 9
    assert undocumented(parser, CLI_DOC.read_text()) == []


def test_an_option_left_out_of_the_page_is_named():
    parser = build_parser()
    text = CLI_DOC.read_text().replace("--dt", "--step")
    assert "capaman replay --dt" in undocumented(parser, text)

"""Running the ``capaman`` command in-process, as the CLI tests do."""

from capaman.cli import main


def run(capsys, *argv):
    """(exit status, stdout, stderr) of ``capaman ARGV``; a traceback on either stream fails."""
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err


def one_line_error(capsys, *argv, match: str = "") -> str:
    """The stderr of ``capaman ARGV``, which must be one ``capaman: error:`` line (holding
    ``match``) with exit status 2."""
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("capaman: error: ") and match in err, err
    return err

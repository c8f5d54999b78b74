"""Logs from elsewhere: playback reads nothing a log names, bounds all work before it starts,
calls corruption an error and truncation a warning, and refuses every crafted field in one line."""

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from capaman.cli import main
from capaman_sim.recording import playback
from capaman_sim.recording.log_reader import read_log
from capaman_sim.recording.mcap_reader import LogCorrupt, LogTooLarge
from capaman_sim.recording.portable_model import AttachedModelError, load_attached_model
from mcap_craft import lie_about_chunk_size, replace_bytes, rewrite, top_records

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")
SECRET = "SECRETCANARYBODY"
ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    log = tmp_path_factory.mktemp("good") / "good.mcap"
    assert main(["replay", "3", "--T", "0.15", "--log", str(log)]) == 0
    return log


def play(capsys, *argv):
    code = main(["play", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def refused(capsys, *argv, match):
    code, out, err = play(capsys, *argv)
    assert code == 2 and err.count("\n") == 1 and err.startswith("capaman: error: ") and match in err, err
    assert "Traceback" not in out + err
    return err


def test_a_rewritten_log_still_plays_and_resimulates_exactly(good, capsys, tmp_path):
    # the crafting below changes one thing at a time: unchanged, the rewritten log plays as the original
    same = rewrite(good, tmp_path / "same.mcap")
    code, out, err = play(capsys, same, "--resimulate")
    assert code == 0 and err == "", err
    assert "re-simulated 301 steps from the log alone: max |qpos difference| = 0.000e+00" in out


@pytest.mark.parametrize(
    "key,value,match",
    [
        ("settle", "1e9", "metadata 'settle' = 1e+09 is outside the limit 0..1 s"),
        ("timestep", "1e-12", "metadata 'timestep' = 1e-12 is outside the limit 1e-05..0.002 s"),
        ("timestep", "nan", "metadata 'timestep' = 'nan' is not a finite number"),
        ("kp", "abc", "metadata 'kp' = 'abc' is not a finite number"),
        ("kv", "1" * 100, "is not a finite number"),
        ("settle", None, "the metadata record lacks 'settle'"),
        ("mode", "backwards", "metadata 'mode' = 'backwards' is not one of feedback, feedforward, open_loop"),
        ("transient", "-1", "metadata 'transient' = -1 is outside the limit 0..1 s"),
    ],
)
def test_crafted_metadata_is_refused_before_any_work(good, capsys, tmp_path, monkeypatch, key, value, match):
    log = rewrite(good, tmp_path / "crafted.mcap", metadata={"capaman": {key: value}})

    def must_not_run(*args, **kwargs):
        raise AssertionError("the simulation ran")

    monkeypatch.setattr(playback, "dynamic_replay", must_not_run)
    monkeypatch.setattr(playback, "load_attached_model", must_not_run)
    refused(capsys, log, "--resimulate", match=match)


@pytest.mark.parametrize(
    "document,match",
    [
        ({"T": 1e9}, "trajectory.json: 'T' = 1e+09 is outside the limit 0.001..30 s"),
        ({"T": "abc"}, "'T' must be a finite number of seconds"),
        ({"control_points": [[[0.9] * 12] * 3] * 2}, "'control_points' must be 3 lists of N_p + 2 numbers"),
        ({"control_points": [[0.9] * 1000] * 3}, "N_p = 998 is outside the limit 4..500"),
        ({"control_points": [[0.9, "x"] + [0.9] * 10] * 3}, "'control_points' must be finite numbers"),
        ({"T": 30.0}, "(T + settle) / dt = (30 s + 1 s) / 0.0001 s = 310,001 steps, more than the limit of 200,000"),
        ([1, 2], "trajectory.json is not a JSON object"),
        ("[" * 100_000, "nested too deeply"),
    ],
)
def test_crafted_trajectories_are_refused_in_one_line(good, capsys, tmp_path, document, match):
    original = json.loads(read_log(good).attachments["trajectory.json"])
    if isinstance(document, dict):
        data = json.dumps({**original, **document}).encode()
    else:
        data = (document if isinstance(document, str) else json.dumps(document)).encode()
    metadata = {"capaman": {"timestep": "0.0001", "settle": "1"}} if "310,001" in match else None
    log = rewrite(good, tmp_path / "crafted.mcap", attachments={"trajectory.json": data}, metadata=metadata)
    refused(capsys, log, "--resimulate", match=match)


@pytest.mark.parametrize(
    "change,match",
    [
        (
            lambda i, m: {**m, "qpos": m["qpos"][:-1]} if i == 10 else m,
            "/capaman/state message 10: 'qpos' must be 19 finite numbers, got 18 values",
        ),
        (
            lambda i, m: {**m, "qpos": m["qpos"][:-1]},  # every state one short: consistent, but not the model's
            "/capaman/state message 0: 'qpos' must be 19 finite numbers (the attached model's nq), got 18 values",
        ),
        (lambda i, m: b"not json" if i == 3 else m, "the /capaman/state message 3 is not valid JSON"),
        (
            lambda i, m: json.dumps({**m, "t": "NaN"}).replace('"NaN"', "NaN").encode() if i == 5 else m,
            "NaN is not a finite number",
        ),
        (lambda i, m: {k: v for k, v in m.items() if k != "t"} if i == 7 else m, "message 7 has no finite 't'"),
        (lambda i, m: {**m, "t": -1.0} if i == 9 else m, "/capaman/state message 9 goes back in time"),
        (
            lambda i, m: {**m, "qvel": "fast"} if i == 0 else m,
            "message 0: 'qvel' must be a list of finite numbers, got str",
        ),
        (lambda i, m: {**m, "qvel": 5} if i == 0 else m, "message 0: 'qvel' must be a list of finite numbers, got int"),
        (lambda i, m: {**m, "t": "soon"} if i == 4 else m, "/capaman/state message 4 has no finite 't'"),
        (lambda i, m: [m] if i == 2 else m, "the /capaman/state message 2 is not a JSON object"),
    ],
)
def test_crafted_states_are_refused_in_one_line(good, capsys, tmp_path, change, match):
    log = rewrite(good, tmp_path / "crafted.mcap", state=change)
    refused(capsys, log, "--resimulate", match=match)


def test_crafted_joint_messages_are_refused_before_the_summary_reads_them(good, capsys, tmp_path):
    source = read_log(good)
    joints = source.messages["/capaman/joints"]
    bad = tmp_path / "joints.mcap"
    rewrite(good, bad)
    log = read_log(bad)
    assert [m for _, m in log.messages["/capaman/joints"]] == [m for _, m in joints]
    # a joint message without tau_sim, then one with a string where a number belongs
    for message, match in (
        ({k: v for k, v in joints[0][1].items() if k != "tau_sim"}, "'tau_sim' must be 3 finite"),
        ({**joints[0][1], "loop_violation_nm": "x"}, "'loop_violation_nm' must be a finite number"),
    ):
        crafted = tmp_path / "crafted.mcap"
        rewrite(good, crafted, extra_messages=[("/capaman/joints", json.dumps(message).encode())])
        refused(capsys, crafted, match=match)


def test_corruption_is_an_error_and_nothing_of_it_is_used(good, capsys, tmp_path, monkeypatch):
    monkeypatch.setattr(playback, "load_attached_model", lambda *a, **k: pytest.fail("a corrupt model compiled"))
    flipped = replace_bytes(good, tmp_path / "flip.mcap", b'density="2700"', b'density="9700"')
    err = refused(capsys, flipped, "--resimulate", match="is corrupt: the attachment 'capaman.xml' at byte")
    assert "fails its CRC" in err
    lying = lie_about_chunk_size(good, tmp_path / "lying.mcap")
    refused(capsys, lying, match="is corrupt: the chunk at byte")
    data = bytearray(good.read_bytes())
    chunk = next(pos for pos, opcode, _ in top_records(bytes(data)) if opcode == 0x06)
    data[chunk + 200] ^= 0xFF  # a byte inside the first chunk's compressed records
    (tmp_path / "chunk.mcap").write_bytes(bytes(data))
    refused(capsys, tmp_path / "chunk.mcap", match="is corrupt: the chunk at byte")
    with pytest.raises(LogCorrupt):
        read_log(tmp_path / "chunk.mcap")


def test_sizes_beyond_the_limits_are_refused_before_they_are_read(good, capsys, tmp_path):
    bomb = rewrite(good, tmp_path / "bomb.mcap", extra_messages=[("/capaman/state", bytes(70 << 20))])
    assert bomb.stat().st_size < 2 << 20  # 70 MiB of zeros compress to a small file
    err = refused(capsys, bomb, match="bytes uncompressed, more than the limit of 67,108,864")
    assert "chunk at byte" in err
    with pytest.raises(LogTooLarge):
        read_log(bomb)
    big = rewrite(good, tmp_path / "big.mcap", extra_messages=[("/capaman/state", b"[" + b" " * (5 << 20) + b"]")])
    refused(capsys, big, match="more than the limit of 4,194,304")


def test_a_truncated_log_plays_what_is_complete_and_says_where_it_ends(good, capsys, tmp_path):
    data = good.read_bytes()
    chunks = [(pos, length) for pos, opcode, length in top_records(data) if opcode == 0x06]
    assert len(chunks) >= 2
    pos, length = chunks[1]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: pos + length // 2])  # inside the second chunk
    code, out, err = play(capsys, cut, "--resimulate")
    assert code == 0, err
    assert (
        err.count("\n") == 1
        and f"is truncated: the file ends early at byte {pos + length // 2:,}, inside the "
        f"CHUNK record at byte {pos:,}; messages complete up to t = "
        in err
    )
    steps = read_log(cut).counts["/capaman/state"]
    assert (
        0 < steps < 301 and f"re-simulated {steps} steps from the log alone: max |qpos difference| = 0.000e+00" in out
    )


HOSTILE_MODELS = {
    "include_absolute": '<mujoco><include file="{canary}.xml"/><worldbody/></mujoco>',
    "include_uppercase": '<mujoco><Include file="{canary}.xml"/><worldbody/></mujoco>',
    "include_relative": '<mujoco><include file="{name}.xml"/><worldbody/></mujoco>',
    "model_asset": '<mujoco><asset><model name="m" file="{canary}.xml"/></asset></mujoco>',
    "entity": "<!DOCTYPE m [<!ENTITY inc \"<include file='{canary}.xml'/>\">]><mujoco>&inc;</mujoco>",
    "mesh_absolute": '<mujoco><asset><mesh name="m" file="{canary}.stl"/></asset></mujoco>',
    "mesh_meshdir": '<mujoco><compiler meshdir="{folder}"/><asset><mesh name="m" file="{name}.stl"/></asset></mujoco>',
    "mesh_not_carried": '<mujoco><asset><mesh name="m" file="{name}.stl"/></asset></mujoco>',
    "texture_dotdot_embed_false": '<mujoco><asset><texture name="t" type="2d" file="../{name}.png" embed="false"/>'
    "</asset></mujoco>",
    "texture_cube": '<mujoco><asset><texture name="t" type="cube" fileright="{canary}.png"/></asset></mujoco>',
    "texturedir": '<mujoco><compiler texturedir="{folder}"/></mujoco>',
    "hfield": '<mujoco><asset><hfield name="h" nrow="20000" ncol="20000" size="1 1 1 1"/></asset></mujoco>',
    "texture_huge": '<mujoco><asset><texture name="t" type="2d" builtin="flat" width="30000" height="30000"/>'
    "</asset></mujoco>",
    "arena": '<mujoco><size memory="8G"/></mujoco>',
    "not_mujoco": '<robot name="r"/>',
}


def canaries(folder: Path) -> dict:
    """Canary files whose names carry a tag and whose contents a secret; decoys of the same names
    in ``folder / 'cwd'``, the working directory of the runs."""
    tag = os.urandom(6).hex()
    name = f"canary_{tag}"
    cwd = folder / "cwd"
    cwd.mkdir()
    for where in (folder, cwd):
        (where / f"{name}.xml").write_text(f'<mujoco><worldbody><body name="{SECRET}"/></worldbody></mujoco>')
        (where / f"{name}.stl").write_bytes(SECRET.encode().ljust(84, b" "))
        (where / f"{name}.png").write_bytes(SECRET.encode())
    return {"tag": tag, "name": name, "canary": str(folder / name), "folder": str(folder), "cwd": cwd}


def test_hostile_models_are_refused_in_one_line_quoting_nothing_local(tmp_path):
    files = canaries(tmp_path)
    for label, template in HOSTILE_MODELS.items():
        with pytest.raises(AttachedModelError) as refusal:
            load_attached_model(template.format(**files), where=f"log {label}")
        message = str(refusal.value)
        assert message.startswith(f"log {label}: ") and "\n" not in message and SECRET not in message, message
    # an asset that travels with the model is used, and only it
    model = load_attached_model(
        f'<mujoco><asset><mesh name="m" file="{files["name"]}.obj"/></asset>'
        '<worldbody><geom type="mesh" mesh="m"/></worldbody></mujoco>',
        {f"{files['name']}.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"},
    )
    assert model.nmesh == 1 and model.mesh_vertnum[0] == 4


PLAY_DRIVER = """
import contextlib, io, json, sys
from capaman.cli import main
results = []
for log, extra in json.loads(sys.argv[1]):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["play", log, *extra])
    results.append([log, extra, code, err.getvalue()])
print(json.dumps(results))
"""


def test_play_opens_no_file_a_hostile_log_names(good, tmp_path):
    """The canary test, end to end: ``play --resimulate`` and ``play --video`` of logs whose model
    names local files (absolute, relative with a decoy in the working directory, ../, meshdir, a
    texture the renderer would open) run under strace, which sees MuJoCo's own C-level opens
    (Python's audit hooks cannot): no system call names a canary, and each run fails in one line
    that echoes nothing of the files."""
    strace = shutil.which("strace")
    assert strace, "strace is missing: scripts/setup.sh installs it"
    files = canaries(tmp_path)
    base = read_log(good).attachments["capaman.xml"].decode()
    hostile = {
        "include_abs": base.replace("<worldbody>", f'<include file="{files["canary"]}.xml"/><worldbody>', 1),
        "include_rel": base.replace("<worldbody>", f'<include file="{files["name"]}.xml"/><worldbody>', 1),
        "include_etc": base.replace("<worldbody>", '<include file="/etc/passwd"/><worldbody>', 1),
        "mesh_meshdir": base.replace("<compiler ", f'<compiler meshdir="{files["folder"]}" ', 1).replace(
            "<asset>", f'<asset><mesh name="canary" file="{files["name"]}.stl"/>', 1
        ),
        "texture_dotdot": base.replace(
            "<asset>", f'<asset><texture name="canary" type="2d" file="../{files["name"]}.png" embed="false"/>', 1
        ),
    }
    runs = []
    for label, xml in hostile.items():
        assert xml != base, label
        log = rewrite(good, tmp_path / f"{label}.mcap", attachments={"capaman.xml": xml.encode()})
        runs += [[str(log), ["--resimulate"]], [str(log), ["--video", str(tmp_path / f"{label}.mp4")]]]
    trace = tmp_path / "strace.txt"
    calls = "open,openat,openat2,creat,stat,lstat,newfstatat,statx,access,faccessat,faccessat2,readlink,readlinkat"
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), PYTHONPATH=str(ROOT))
    result = subprocess.run(
        [
            strace,
            "-f",
            "-qq",
            "-e",
            f"trace={calls}",
            "-o",
            str(trace),
            sys.executable,
            "-c",
            PLAY_DRIVER,
            json.dumps(runs),
        ],
        cwd=files["cwd"],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    opened = [line for line in trace.read_text().splitlines() if files["tag"] in line]
    assert opened == [], opened[:3]
    for log, extra, code, err in json.loads(result.stdout):
        assert code == 2 and err.count("\n") == 1 and err.startswith("capaman: error: "), (log, extra, err)
        assert "refused" in err and SECRET not in err and "root:" not in err, err
    assert not list(tmp_path.glob("*.mp4")) and not list(files["cwd"].rglob("MUJOCO_LOG.TXT"))


def tetrahedron_stl() -> bytes:
    import struct

    v = [(0, 0, 0), (0.05, 0, 0), (0, 0.05, 0), (0, 0, 0.05)]
    faces = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
    body = b"".join(struct.pack("<12fH", 0, 0, 0, *v[a], *v[b], *v[c], 0) for a, b, c in faces)
    return b"tetrahedron".ljust(80, b" ") + struct.pack("<I", len(faces)) + body


def test_a_log_carries_a_self_contained_model_that_plays_anywhere(capsys, tmp_path, monkeypatch):
    """A model that includes a file and names a mesh and a texture relative to itself is logged
    fully resolved with its assets attached; the log then plays, renders and re-simulates exactly
    from another folder where decoys of those names sit."""
    import imageio.v3 as iio

    source = tmp_path / "model"
    (source / "parts").mkdir(parents=True)
    (source / "meshes").mkdir()
    (source / "textures").mkdir()
    (source / "meshes" / "tet.stl").write_bytes(tetrahedron_stl())
    (source / "textures" / "wood.png").write_bytes(
        iio.imwrite("<bytes>", np.full((8, 8, 3), 150, np.uint8), extension=".png")
    )
    text = (ROOT / "models" / "capaman.xml").read_text()
    light = '<light name="key" pos="0.4 -0.6 1.2" dir="-0.3 0.5 -1" directional="true"/>'
    assert light in text
    (source / "parts" / "scenery.xml").write_text(
        f'<mujoco>{light}<geom name="tet" type="mesh" mesh="tet" pos="0.3 0.3 0" material="wood"/></mujoco>'
    )
    text = text.replace(light, '<include file="parts/scenery.xml"/>', 1)
    text = text.replace("<compiler ", '<compiler meshdir="meshes" texturedir="textures" ', 1)
    text = text.replace(
        "<asset>",
        '<asset><mesh name="tet" file="tet.stl"/><texture name="wood" type="2d" '
        'file="wood.png"/><material name="wood" texture="wood"/>',
        1,
    )
    (source / "main.xml").write_text(text)
    log = tmp_path / "run.mcap"
    assert main(["--model", str(source / "main.xml"), "replay", "3", "--T", "0.15", "--log", str(log)]) == 0
    capsys.readouterr()
    contents = read_log(log)
    assert {"capaman.xml", "trajectory.json", "assets/tet.stl", "assets/wood.png"} <= set(contents.attachments)
    attached = contents.attachments["capaman.xml"].decode()
    assert "include" not in attached and "meshdir" not in attached and 'file="tet.stl"' in attached
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "tet.stl").write_bytes(b"decoy")
    (elsewhere / "wood.png").write_bytes(b"decoy")
    shutil.copy(log, elsewhere / "run.mcap")
    shutil.rmtree(source)
    monkeypatch.chdir(elsewhere)
    code, out, err = play(capsys, "run.mcap", "--resimulate", "--video", "run.gif")
    assert code == 0, err
    assert "re-simulated 301 steps from the log alone: max |qpos difference| = 0.000e+00" in out
    assert iio.imread("run.gif", index=None).shape[0] > 2  # the motion, between its two held poses


def png(width: int, height: int) -> bytes:
    """A valid PNG whose header declares width x height (one row of data: it is refused, or
    decoded, from the header's size)."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    rows = zlib.compress(b"".join(b"\0" + bytes(3 * width) for _ in range(min(height, 64))), 9)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
        + chunk(b"IDAT", rows)
        + chunk(b"IEND", b"")
    )


WORLD = "<worldbody><geom size='1'/></worldbody>"
COSTLY_MODELS = {  # each compiled (or rendered) by MuJoCo 4.0.1 costs GBs or never ends (issue 21)
    "nuser_geom": (f'<mujoco><size nuser_geom="10000000"/>{WORLD}</mujoco>', "nuser_geom='10000000' is outside"),
    "nuser_body": (f'<mujoco><size nuser_body="100000000"/>{WORLD}</mujoco>', "nuser_body='100000000' is outside"),
    "nuserdata": (f'<mujoco><size nuserdata="100000000"/>{WORLD}</mujoco>', "nuserdata='100000000' is outside"),
    "nkey": (f'<mujoco><size nkey="1000000"/>{WORLD}</mujoco>', "nkey='1000000' is outside the limit 0..1000"),
    "njmax": (f'<mujoco><size njmax="1000000"/>{WORLD}</mujoco>', "njmax='1000000' is outside"),
    "cone": (
        f'<mujoco><asset><mesh name="m" builtin="cone" params="1000000 1"/></asset>{WORLD}</mujoco>',
        "builtin mesh",
    ),
    "plate": (
        f'<mujoco><asset><mesh name="m" builtin="plate" params="100000 100000"/></asset>{WORLD}</mujoco>',
        "builtin mesh",
    ),
    "custom": (
        "<mujoco><custom>"
        + "".join(f'<numeric name="n{i}" size="10000000"/>' for i in range(20))
        + f"</custom>{WORLD}</mujoco>",
        "sizes total 200,000,000 values",
    ),
    "quality": (
        f'<mujoco><visual><quality numslices="20000"/></visual>{WORLD}</mujoco>',
        "numslices='20000' is outside the limit 0..256",
    ),
    "iterations": (f'<mujoco><option iterations="1000000000"/>{WORLD}</mujoco>', "iterations='1000000000'"),
    "png": (
        f'<mujoco><asset><texture name="t" type="2d" file="big.png"/></asset>{WORLD}</mujoco>',
        "a texture of 144,000,000 pixels exceeds",
    ),
    "png x4": (
        "<mujoco><asset>"
        + "".join(f'<texture name="t{i}" type="2d" file="mid.png"/>' for i in range(4))
        + f"</asset>{WORLD}</mujoco>",
        "decode to 9,000,000 pixels (every use of an image counted)",
    ),
    "cube faces": (
        '<mujoco><asset><texture name="t" type="cube" fileright="mid.png" fileleft="mid.png" '
        f'fileup="mid.png" filedown="mid.png"/></asset>{WORLD}</mujoco>',
        "a texture of 9,000,000 pixels",
    ),
    "not png": (f'<mujoco><asset><texture name="t" type="2d" file="raw.png"/></asset>{WORLD}</mujoco>', "is not a PNG"),
}


@pytest.mark.parametrize("label", list(COSTLY_MODELS))
def test_a_model_that_declares_a_costly_size_is_refused_before_mujoco_sees_it(label, monkeypatch):
    import mujoco

    xml, match = COSTLY_MODELS[label]
    assets = {"big.png": png(12_000, 12_000), "mid.png": png(1500, 1500), "raw.png": b"\x00" * 64}
    compiled = []
    monkeypatch.setattr(mujoco.MjModel, "from_xml_string", lambda *a: compiled.append(a))
    with pytest.raises(AttachedModelError, match=re.escape(match)) as refusal:
        load_attached_model(xml, assets)
    assert compiled == [] and "\n" not in str(refusal.value)


def test_sizes_within_the_limits_compile_and_the_png_header_is_the_decoded_size():
    model = load_attached_model(
        '<mujoco><size nkey="3" nuser_geom="2" nuserdata="10"/>'
        '<custom><numeric name="n" size="5"/></custom>'
        '<visual><quality numslices="32"/></visual>'
        '<asset><texture name="t" type="2d" file="a.png"/>'
        '<texture name="u" type="2d" file="a.png"/></asset>' + WORLD + "</mujoco>",
        {"a.png": png(64, 32)},
    )
    assert model.nkey == 3 and model.nuser_geom == 2 and model.nuserdata == 10 and model.vis.quality.numslices == 32
    assert list(model.tex_width) == [64, 64] and list(model.tex_height) == [32, 32]


def test_play_compiles_the_attached_model_once_and_walks_its_states_once(good, capsys, monkeypatch):
    calls, walks = [], []
    real, walk = playback.load_attached_model, playback._walk_states
    monkeypatch.setattr(playback, "load_attached_model", lambda *a: calls.append(1) or real(*a))
    monkeypatch.setattr(playback, "_walk_states", lambda log: walks.append(1) or walk(log))
    code, out, err = play(capsys, good, "--resimulate")
    assert code == 0 and "re-simulated 301 steps" in out, err
    assert len(calls) == 1 and len(walks) == 1


def test_only_the_read_topics_are_decoded_and_decoded_values_are_bounded(good, capsys, tmp_path, monkeypatch):
    # 4 MiB of nested arrays on a topic the package never reads: counted, not decoded
    nested = b"[" * 2_000_000 + b"]" * 2_000_000
    unread = rewrite(good, tmp_path / "unread.mcap", extra_messages=[("/other\n\x1b]0;title\x07", nested)])
    code, out, err = play(capsys, unread)
    assert code == 0, err
    assert "\x1b" not in out + err and "\x07" not in out + err and "/other?" in out  # the name shown escaped
    # on a topic it reads, the lists and objects of a message are counted before decoding
    crowded = rewrite(good, tmp_path / "crowded.mcap", state=lambda i, m: dict(m, extra=[[0]] * 100) if i == 5 else m)
    refused(
        capsys,
        crowded,
        match="the /capaman/state message 5 holds 104 JSON lists and objects, more than the limit of 64",
    )
    # and the values of all messages (the limit made small: the log has 81 per step)
    from capaman_sim.limits import LIMITS, Limit

    monkeypatch.setitem(LIMITS, "log_values", Limit(0, 1000, "values", "test"))
    refused(capsys, good, match="more than 1,000 JSON values in its messages")

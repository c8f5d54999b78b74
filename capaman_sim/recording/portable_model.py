"""The model a log carries: written self-contained, compiled back from memory alone.

**Reading a model that came from elsewhere** (:func:`load_attached_model`). MuJoCo has no switch
that keeps it off the disk: it looks a file up in the ``assets`` dict it is given, then on disk,
and it opens ``<include>``, ``<model>`` and ``<flexcomp file>`` while *parsing*; textures with
``embed="false"`` are opened later by the renderer. So the text is checked first with Python's
own XML parser, and MuJoCo is handed the re-serialised tree that was checked (never the original
text, so the two parsers cannot disagree) and only the assets that travel with it. Refused, in one
line that quotes only the log's own text, never a local file:

* a DOCTYPE or ENTITY declaration, a root other than ``<mujoco>``, namespaced names;
* the elements ``include model attach plugin extension instance`` (compared without regard to
  case: MuJoCo opens ``<Include>`` before its schema check rejects it), and those that size
  unbounded work without naming a file and that a CaPaMan does not use, ``replicate flexcomp
  flex composite skin hfield``;
* the attributes ``meshdir texturedir assetdir filename passthrough embed``; any ``file*``
  attribute whose value is not the bare name of an asset carried with the model;
* sizes beyond :mod:`capaman_sim.limits` (text, elements, nesting, texture pixels, offscreen
  buffer, shadow map, ``<size memory>``); after compiling, a texture without data.

**Writing a model into a log** (:func:`portable_mjcf`). A model file may include others and name
meshes and textures relative to itself. The log gets the fully resolved MJCF (MuJoCo expands the
includes; ``savecompiled`` off keeps every number at full precision) and every file asset it reads,
renamed to bare names; playback then never depends on the current directory. The portable form is
checked the way playback will read it, and must compile to the same model array for array.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path, PurePath
from xml.parsers import expat

import mujoco
import numpy as np

from ..calibration import calibrated_model, calibrated_spec
from ..errors import ModelError, one_line
from ..limits import LIMITS, limit_high, limit_text

ASSET_PREFIX = "assets/"  # a mesh or texture travels in a log as the attachment "assets/<bare name>"
FILE_ELEMENTS = frozenset({"include", "model", "attach", "plugin", "extension", "instance"})
UNBOUNDED_ELEMENTS = frozenset({"replicate", "flexcomp", "flex", "composite", "skin", "hfield"})
FORBIDDEN_ATTRIBUTES = frozenset({"meshdir", "texturedir", "assetdir", "filename", "passthrough", "embed"})
MAX_NAME_CHARS = 255
_ARENA = re.compile(r"^\s*(\d+)\s*([KMGTPE]?)\s*$", re.IGNORECASE)


class AttachedModelError(ModelError):
    """A model from elsewhere (a log's attachment) that is refused or does not compile."""


def _quote(value: str, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "...'"


class _Declaration(Exception):
    """Raised inside the expat pass at the first declaration (never leaves this module)."""


def _refuse_declaration(*_):
    raise _Declaration


def _reject_declarations(text: str) -> None:
    """A first pass with a bare expat parser: no DOCTYPE, no ENTITY, no external reference
    (ElementTree would expand an internal entity holding ``<include file=...>`` into an element)."""
    parser = expat.ParserCreate()
    parser.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)
    for handler in (
        "StartDoctypeDeclHandler",
        "EntityDeclHandler",
        "UnparsedEntityDeclHandler",
        "NotationDeclHandler",
        "ExternalEntityRefHandler",
    ):
        setattr(parser, handler, _refuse_declaration)
    try:
        parser.Parse(text, True)
    except _Declaration:
        raise AttachedModelError("the model has a DOCTYPE or ENTITY declaration (refused)") from None
    except expat.ExpatError as exc:
        raise AttachedModelError(
            f"the model is not well-formed XML ({expat.errors.messages[exc.code]}, "
            f"line {exc.lineno}, column {exc.offset})"
        ) from None


def _integer(element, name: str, default: int = 0) -> int:
    value = element.get(name)
    if value is None:
        return default
    try:
        return int(value.strip())
    except ValueError:
        raise AttachedModelError(f"<{element.tag}> {name}={_quote(value)} is not an integer") from None


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
TEXTURE_FILE_ATTRIBUTES = ("file", "fileright", "fileleft", "fileup", "filedown", "filefront", "fileback")
USER_SIZES = (
    "nuser_body",
    "nuser_jnt",
    "nuser_geom",
    "nuser_site",
    "nuser_cam",
    "nuser_tendon",
    "nuser_actuator",
    "nuser_sensor",
)
QUALITY_SIZES = ("numslices", "numstacks", "numquads", "offsamples")


def _check_limit(element, name: str, limit: str, default: int = 0) -> int:
    """The integer attribute ``name`` of ``element``, refused outside limit ``limit``."""
    value = _integer(element, name, default)
    if not LIMITS[limit].low <= value <= LIMITS[limit].high:
        raise AttachedModelError(
            f"<{element.tag}> {name}={_quote(element.get(name))} is outside the limit "
            f"{limit_text(limit)} ({LIMITS[limit].reason})"
        )
    return value


def png_size(data: bytes, name: str) -> tuple[int, int]:
    """(width, height) from a PNG's header (its IHDR chunk), read before anything decodes it;
    any other image format is refused: only a PNG says its decoded size in a fixed place."""
    if len(data) < 24 or not data.startswith(PNG_SIGNATURE) or data[12:16] != b"IHDR":
        raise AttachedModelError(
            f"the texture image {_quote(name)} is not a PNG (refused: a log's model carries "
            "its images as PNG, whose header gives the decoded size)"
        )
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def _texture_pixels(element, assets: Mapping[str, bytes]) -> int:
    """Pixels one ``<texture>`` decodes to: its images' (PNG headers), else its builtin size
    (six faces for a cube or skybox)."""
    files = [element.get(name) for name in TEXTURE_FILE_ATTRIBUTES if element.get(name)]
    if files:
        total = 0
        for name in files:
            width, height = png_size(assets[name], name)
            total += width * height
        return total
    width, height = _integer(element, "width"), _integer(element, "height")
    if width < 0 or height < 0:
        raise AttachedModelError(f"a texture of {width} x {height} pixels has a negative size")
    faces = 6 if (element.get("type") or "").strip() in ("cube", "skybox") else 1
    return width * height * faces


def _check_sizes(element, tag: str, assets: Mapping[str, bytes]) -> int:
    """Refuse a size ``element`` declares beyond its limit (every size MuJoCo allocates by at
    compile or render time); returns the pixels a ``<texture>`` decodes to (0 for any other)."""
    if tag == "texture":
        pixels = _texture_pixels(element, assets)
        if pixels > limit_high("texture_pixels"):
            raise AttachedModelError(
                f"a texture of {pixels:,} pixels exceeds the limit of {limit_high('texture_pixels'):,} pixels"
            )
        return pixels
    if tag == "global":
        for name in ("offwidth", "offheight"):
            if not 0 <= _integer(element, name) <= limit_high("offscreen_pixels"):
                raise AttachedModelError(f"<visual><global> {name} exceeds {limit_high('offscreen_pixels')} px")
    elif tag == "quality":
        if not 0 <= _integer(element, "shadowsize") <= limit_high("shadow_pixels"):
            raise AttachedModelError(f"<visual><quality> shadowsize exceeds {limit_high('shadow_pixels')} px")
        for name in QUALITY_SIZES:
            _check_limit(element, name, "render_quality")
    elif tag == "size":
        _check_limit(element, "nkey", "mjcf_keys")
        _check_limit(element, "nuserdata", "mjcf_userdata")
        for name in ("njmax", "nconmax"):
            _check_limit(element, name, "mjcf_constraints", -1)
        _check_limit(element, "nstack", "mjcf_userdata", -1)
        for name in element.attrib:
            if name.startswith("nuser_"):
                _check_limit(element, name, "mjcf_user", -1)
        value = element.get("memory")
        if value is not None and value.strip() != "-1":
            match = _ARENA.match(value)
            if match is None:
                raise AttachedModelError(f"<size> memory={_quote(value)} is not a size")
            scale = 1024 ** (" KMGTPE".index(match.group(2).upper() or " "))
            if int(match.group(1)) * scale > limit_high("arena_bytes"):
                raise AttachedModelError(f"<size> memory={_quote(value)} exceeds {limit_high('arena_bytes') >> 20} MiB")
    elif tag == "option":
        for name in element.attrib:
            if name.endswith("iterations") or name == "sdf_initpoints":
                _check_limit(element, name, "mjcf_iterations")
    elif tag == "mesh" and element.get("builtin") is not None:
        raise AttachedModelError(
            f"the model has a builtin mesh (<mesh builtin={_quote(element.get('builtin'))}>), "
            "whose parameters size unbounded work and which a CaPaMan does not use (refused)"
        )
    return 0


def _bare_name(value) -> bool:
    return (
        isinstance(value, str)
        and 0 < len(value) <= MAX_NAME_CHARS
        and value.strip() == value
        and value not in (".", "..")
        and not any(c in value for c in "/\\:\0")
        and value.isprintable()
    )


def _check_assets(assets: Mapping[str, bytes]) -> None:
    total = 0
    for name, data in assets.items():
        if not _bare_name(name):
            raise AttachedModelError(f"asset name {_quote(name)} is not a bare file name")
        if not isinstance(data, (bytes, bytearray)) or len(data) > limit_high("log_attachment_bytes"):
            raise AttachedModelError(
                f"asset {_quote(name)} is not bytes of at most {limit_high('log_attachment_bytes') >> 20} MiB"
            )
        total += len(data)
    if total > limit_high("mjcf_assets_bytes"):
        raise AttachedModelError(
            f"the model's assets total {total:,} bytes, more than the limit of {limit_high('mjcf_assets_bytes'):,}"
        )


def _check_element(element, assets: Mapping[str, bytes]) -> int:
    """Refuse one element (module docstring); returns the texture pixels it decodes to."""
    if not isinstance(element.tag, str) or "{" in element.tag or ":" in element.tag:
        raise AttachedModelError("the model uses XML namespaces (refused)")
    tag = element.tag.lower()
    if tag in FILE_ELEMENTS:
        raise AttachedModelError(
            f"the model has an <{element.tag}> element, which would read other files "
            "(refused: a log's model must be self-contained)"
        )
    if tag in UNBOUNDED_ELEMENTS:
        raise AttachedModelError(f"the model has a <{element.tag}> element (not used by a CaPaMan; refused)")
    for name, value in element.attrib.items():
        lower = name.lower()
        if "{" in name or ":" in name:
            raise AttachedModelError("the model uses XML namespaces (refused)")
        if lower in FORBIDDEN_ATTRIBUTES:
            raise AttachedModelError(f"<{element.tag}> has the attribute '{name}', which directs file access (refused)")
        if lower.startswith("file"):
            if not _bare_name(value):
                raise AttachedModelError(
                    f"<{element.tag}> {name}={_quote(value)} is a path, not the name of an asset "
                    "carried with the model (refused)"
                )
            if value not in assets:
                raise AttachedModelError(
                    f"<{element.tag}> {name}={_quote(value)} names an asset that does not "
                    "travel with the model (refused)"
                )
    return _check_sizes(element, tag, assets)


def check_attached_mjcf(xml: str, assets: Mapping[str, bytes] | None = None) -> str:
    """Check MJCF text from elsewhere (module docstring); returns the canonical text -- the checked
    tree, serialised -- that may be compiled with ``assets``. Raises :class:`AttachedModelError`."""
    assets = assets or {}
    if not isinstance(xml, str):
        raise AttachedModelError("the model text must be a string")
    if len(xml) > limit_high("mjcf_chars"):
        raise AttachedModelError(
            f"the model has {len(xml):,} characters, more than the limit of {limit_high('mjcf_chars'):,}"
        )
    _check_assets(assets)
    _reject_declarations(xml)
    try:
        root = ET.fromstring(xml)  # comments and processing instructions are dropped
    except ET.ParseError as exc:
        raise AttachedModelError(f"the model is not well-formed XML ({exc})") from None
    if root.tag != "mujoco":
        raise AttachedModelError(f"the model's root element is <{_quote(str(root.tag))[1:-1]}>, not <mujoco>")
    count, pixels, custom, stack = 0, 0, 0, [(root, 1)]
    while stack:  # an iterative walk: the depth is bounded without recursion
        element, depth = stack.pop()
        count += 1
        if count > limit_high("mjcf_elements") or depth > limit_high("mjcf_depth"):
            raise AttachedModelError(
                f"the model has more than {limit_high('mjcf_elements'):,} elements or nests deeper "
                f"than {limit_high('mjcf_depth')}"
            )
        pixels += _check_element(element, assets)
        if element.tag == "numeric":
            custom += max(_integer(element, "size"), len((element.get("data") or "").split()))
        stack.extend((child, depth + 1) for child in element)
    if pixels > limit_high("texture_pixels_total"):
        raise AttachedModelError(
            f"the model's textures decode to {pixels:,} pixels (every use of an image "
            f"counted), more than the limit of {limit_high('texture_pixels_total'):,}"
        )
    if custom > limit_high("mjcf_custom_values"):
        raise AttachedModelError(
            f"the model's <custom><numeric> sizes total {custom:,} values, more than the limit "
            f"of {limit_high('mjcf_custom_values'):,}"
        )
    return ET.tostring(root, encoding="unicode")


def load_attached_model(
    xml, assets: Mapping[str, bytes] | None = None, where: str = "the attached model"
) -> mujoco.MjModel:
    """Compile MJCF text (or UTF-8 bytes) from elsewhere from memory only: checked by
    :func:`check_attached_mjcf`, compiled from ``assets`` alone, and refused if a compiled texture
    has no data. ``where`` starts the error line. Raises :class:`AttachedModelError`."""
    assets = dict(assets or {})
    try:
        if isinstance(xml, (bytes, bytearray)):
            try:
                xml = bytes(xml).decode("utf-8")
            except UnicodeDecodeError as exc:
                raise AttachedModelError(f"the model is not UTF-8 text (byte {exc.start})") from None
        canonical = check_attached_mjcf(xml, assets)
        try:
            model = mujoco.MjModel.from_xml_string(canonical, assets)
        except ValueError as exc:  # MuJoCo's compile errors: it only saw the log's own text and assets
            raise AttachedModelError(f"the model does not compile: {one_line(exc)}") from None
        for t in range(model.ntex):
            if model.tex_adr[t] < 0 or model.tex_width[t] * model.tex_height[t] * model.tex_nchannel[t] == 0:
                name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_TEXTURE, t) or f"#{t}"
                raise AttachedModelError(f"texture {_quote(name)} has no data in the model (refused)")
    except AttachedModelError as exc:
        raise AttachedModelError(f"{where}: {exc}") from None
    return model


def model_differences(a: mujoco.MjModel, b: mujoco.MjModel) -> list[str]:
    """Names of the compiled arrays and option, visual and statistic fields in which two models
    differ (bit for bit; NaN equals NaN); file paths, which a portable model renames, are not
    compared."""
    ignore = {
        "paths",
        "npaths",
        "tex_pathadr",
        "mesh_pathadr",
        "hfield_pathadr",
        "skin_pathadr",
        "nbuffer",
    }  # the buffer holds the paths too
    differences = []
    for name in dir(a):
        if name.startswith("_") or name in ignore:
            continue
        x = getattr(a, name)
        if isinstance(x, np.ndarray):
            y = getattr(b, name)
            if x.shape != y.shape or not np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
                differences.append(name)
        elif isinstance(x, (int, bytes)) and x != getattr(b, name):
            differences.append(name)
    for struct in ("opt", "vis", "stat"):
        differences.extend(_struct_differences(getattr(a, struct), getattr(b, struct), struct))
    return differences


def _struct_differences(a, b, prefix: str) -> list[str]:
    out = []
    for name in dir(a):
        if name.startswith("_"):
            continue
        x, y = getattr(a, name), getattr(b, name)
        if callable(x):
            continue
        if isinstance(x, (int, float, np.ndarray, bool)):
            if not np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True):
                out.append(f"{prefix}.{name}")
        elif not isinstance(x, (str, bytes)) and prefix.count(".") < 2:
            out.extend(_struct_differences(x, y, f"{prefix}.{name}"))
    return out


def portable_mjcf(path, calibration=None, reference: mujoco.MjModel | None = None) -> tuple[str, dict[str, bytes]]:
    """The self-contained form of the MJCF file ``path`` for a log: the fully resolved MJCF text and
    the file assets it reads ({bare name: bytes}), checked to compile, from memory, to the same
    model as the file -- under ``calibration`` (a :class:`~capaman_sim.calibration.Calibration`,
    default none: the file as it is), written from the calibrated spec, so that the log holds the
    very model that ran. ``reference`` is that model, compiled by the caller from ``path`` under
    ``calibration`` (compiled here when not given): the portable form must compile to it, array
    for array. Raises :class:`~capaman_sim.errors.ModelError`."""
    path = Path(path)
    if calibration is not None:
        spec, calibration = calibrated_spec(path, calibration)
    else:
        try:
            spec = mujoco.MjSpec.from_file(str(path))
        except ValueError as exc:
            raise ModelError(f"model {path} does not parse: {one_line(exc)}") from None
    base = Path(spec.modelfiledir or path.parent)
    assets: dict[str, bytes] = {}
    by_source: dict[Path, str] = {}

    def take(file: str, directory: str) -> str:
        source = (
            Path(file)
            if Path(file).is_absolute()
            else (Path(directory) / file if Path(directory).is_absolute() else base / directory / file)
        )
        source = source.resolve()
        if source not in by_source:
            try:
                data = source.read_bytes()
            except OSError as exc:
                raise ModelError(f"model {path}: cannot read its asset {file}: {exc.strerror}") from None
            name, stem, suffix, k = source.name, PurePath(source.name).stem, PurePath(source.name).suffix, 1
            while name in assets:  # one basename from two folders: keep both, the suffix tells the decoder
                name, k = f"{stem}_{k}{suffix}", k + 1
            assets[name] = data
            by_source[source] = name
        return by_source[source]

    for elements, directory in (
        (spec.meshes, spec.meshdir),
        (spec.hfields, spec.meshdir),
        (spec.skins, spec.meshdir),
        (spec.textures, spec.texturedir),
    ):
        for element in elements:
            if element.file:
                element.file = take(element.file, directory)
    for texture in spec.textures:
        faces = list(texture.cubefiles)
        if any(faces):
            texture.cubefiles = [take(f, spec.texturedir) if f else "" for f in faces]
    if spec.plugins:
        raise ModelError(f"model {path} uses engine plugins, which a log cannot carry")
    spec.meshdir = ""
    spec.texturedir = ""
    spec.assets = assets  # to_xml compiles the spec: from these bytes, not from the working directory
    spec.compiler.savecompiled = False  # full-precision numbers (the default writes 6 digits)
    try:
        xml = spec.to_xml()
        if reference is None:
            reference = (
                mujoco.MjModel.from_xml_path(str(path))
                if calibration is None
                else calibrated_model(path, calibration)[0]
            )
    except ValueError as exc:
        raise ModelError(f"model {path} does not compile: {one_line(exc)}") from None
    try:
        portable = load_attached_model(xml, assets, f"model {path}")
    except AttachedModelError as exc:
        raise ModelError(f"{exc} (so it cannot travel in a log)") from None
    differences = model_differences(reference, portable)
    if differences:
        raise ModelError(
            f"model {path}: its self-contained form compiles differently "
            f"({', '.join(differences[:5])}), so it cannot travel in a log"
        )
    return xml, assets


def attached_assets(attachments: Mapping[str, bytes]) -> dict[str, bytes]:
    """The model's assets among a log's attachments: ``assets/<name>`` -> {name: bytes}."""
    return {name[len(ASSET_PREFIX) :]: data for name, data in attachments.items() if name.startswith(ASSET_PREFIX)}

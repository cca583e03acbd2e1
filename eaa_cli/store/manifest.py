"""Manifests and ids: canonical JSON, artefact ids, provenance (code, libraries, CPU kernels)
and the records the store returns (:class:`Manifest`, :class:`VerifyResult`, :class:`LineageNode`,
:class:`GcReport`).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import functools
import hashlib
import hmac
import importlib.metadata
import json
import logging
import os
import platform
import re
import subprocess
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from eaa_cli.errors import ConfigError, is_real
from eaa_cli.sources import stage_source_digest

__all__ = [
    "CHUNK",
    "DEFAULT_ROOT",
    "DIGESTED_FIELDS",
    "GcReport",
    "HEX_RE",
    "ID_LENGTH",
    "ID_RE",
    "KEY_ENV",
    "KIND_RE",
    "LIBRARIES",
    "LineageNode",
    "MANIFEST_FIELDS",
    "MANIFEST_FILE",
    "MANIFEST_SCHEMA",
    "MIN_PREFIX",
    "Manifest",
    "NAME_MAX",
    "NAME_RE",
    "OPTIONAL_FIELDS",
    "READABLE_SCHEMAS",
    "UTC_FORMAT",
    "VerifyResult",
    "artifact_id",
    "built_by",
    "canonical_json",
    "check_name",
    "code_info",
    "file_sha256",
    "is_stale",
    "library_versions",
    "plain",
    "utc_now",
]

logger = logging.getLogger(__name__)

MANIFEST_SCHEMA = "eaa.manifest/2"
"""the schema every new manifest is written with (``/2`` adds ``digest``)"""
READABLE_SCHEMAS = ("eaa.manifest/1", MANIFEST_SCHEMA)  # /1: no digest (older stores)
KEY_ENV = "EAA_STORE_KEY"
"""environment variable holding a shared store's signing key (see :class:`ArtifactStore`)"""
DEFAULT_ROOT = "./artifacts"
MANIFEST_FILE = "manifest.json"

# Libraries whose versions every manifest records (DESIGN.md §3; spec/ecosystem_notes.md §6).
LIBRARIES = ("numpy", "torch", "scikit-learn", "pettingzoo", "gymnasium", "mcap")

ID_LENGTH = 12
CHUNK = 1 << 20
MIN_PREFIX = 4
NAME_MAX = 100
ID_RE = re.compile(r"[0-9a-f]{12}")
HEX_RE = re.compile(r"[0-9a-f]+")
NAME_RE = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]*")
KIND_RE = re.compile(r"[a-z][a-z0-9_-]*")
# An alias temp file (".names/.<name>.<pid>.<token>") older than this is debris of a crash.

MANIFEST_FIELDS = (
    "schema",
    "id",
    "kind",
    "stage",
    "config",
    "inputs",
    "outputs",
    "metrics",
    "seed",
    "code",
    "libraries",
    "command",
    "created_utc",
    "wall_time_s",
    "digest",
)
DIGESTED_FIELDS = MANIFEST_FIELDS[:-1]  # everything but the digest itself
OPTIONAL_FIELDS = ("cpu_time_s",)
"""Fields a manifest stores (and digests) only when set, so that manifests written before they
existed still read and verify."""


# --- canonical JSON and hashing -------------------------------------------------------------------


def _json_default(obj: Any) -> Any:
    """Convert the few non-JSON types that configs and metrics commonly hold."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    tolist = getattr(obj, "tolist", None)  # numpy scalars and arrays, torch tensors
    if callable(tolist):
        return tolist()
    raise TypeError(f"{type(obj).__name__} is not JSON-serialisable: {obj!r}")


def canonical_json(obj: Any) -> str:
    """The canonical JSON text of ``obj``: sorted keys, no whitespace (STYLE.md rule 8).

    This is the only form that is ever hashed. Dataclasses become dicts, paths strings, sets sorted
    lists, numpy/torch values lists or scalars; any other non-JSON type raises ``TypeError``.

    Notes
    -----
    Floats are written with ``repr`` (shortest round-trip form), so equal floats give equal text.
    Non-finite floats are written as ``NaN``/``Infinity`` (Python's JSON dialect) rather than
    refused, so a NaN metric never throws away a finished build.

    Examples
    --------
    >>> canonical_json({"b": 1, "a": [1.5, None]})
    '{"a":[1.5,null],"b":1}'
    """
    return json.dumps(
        obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, default=_json_default
    )


def plain(obj: Any) -> Any:
    """``obj`` as plain JSON values (what reading its canonical JSON back gives)."""
    return json.loads(canonical_json(obj))


def file_sha256(path: str | os.PathLike[str]) -> str:
    """The hex sha256 digest of a file's bytes, read in 1 MiB chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


def check_name(name: Any) -> None:
    """Raise ConfigError unless ``name`` can be an artefact alias (stages check ``--name`` with it
    before any work starts)."""
    if (
        not isinstance(name, str)
        or len(name) > NAME_MAX
        or not NAME_RE.fullmatch(name)
        or ID_RE.fullmatch(name)
    ):
        raise ConfigError(
            f"an artefact name must be 1-{NAME_MAX} characters from A-Z a-z 0-9 . _ -, not "
            f"start with '.', and not be 12 lowercase hex characters (an id); got {name!r}."
        )


def artifact_id(
    stage: str, config: Mapping[str, Any], inputs: Sequence[str], code_version: str
) -> str:
    """The 12-hex-character id of the artefact built by ``stage`` from ``config`` and ``inputs``.

    It is ``sha256(canonical_json({stage, config, inputs, code_version}))[:12]``: a pure function of
    what the artefact is built from, never of time, host, pid or dict order, so the same cell gets
    the same id on every machine and is not recomputed (DESIGN.md §3).

    ``code_version`` is the *package version* (``eaa_cli.__version__``), deliberately not the git
    commit: every commit would otherwise invalidate every cached cell of a sweep, including commits
    that only touch docs or tests. The commit and dirty flag are recorded in the manifest (``code``)
    for provenance; bump the package version when a change alters results, or rebuild with
    ``--force``.

    Parameters
    ----------
    inputs : input artefact ids, in the stage's order (order carries meaning: teacher before tree).

    Examples
    --------
    >>> a = artifact_id("distill", {"max_depth": 8, "seed": 0}, ["3f9c2a1b7d04"], "0.1.0")
    >>> a == artifact_id("distill", {"seed": 0, "max_depth": 8}, ["3f9c2a1b7d04"], "0.1.0")
    True
    """
    if isinstance(inputs, str):
        raise TypeError("inputs must be a sequence of artefact ids, not one string")
    key = {
        "stage": stage,
        "config": config,
        "inputs": list(inputs),
        "code_version": code_version,
    }
    return hashlib.sha256(canonical_json(key).encode("utf-8")).hexdigest()[:ID_LENGTH]


# --- provenance (cached per process) --------------------------------------------------------------


@functools.cache
def library_versions() -> dict[str, str | None]:
    """Versions of Python and of the libraries in :data:`LIBRARIES` (``None`` if not installed)."""
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in LIBRARIES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def _git(args: list[str], cwd: Path) -> str | None:
    """stdout of a read-only git command in ``cwd``, or ``None`` on any failure."""
    env = {**os.environ, "GIT_OPTIONAL_LOCKS": "0"}  # `git status` must not rewrite the index
    try:
        done = subprocess.run(
            ["git", *args],
            cwd=cwd,
            env=env,
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout if done.returncode == 0 else None


@functools.cache
def code_info() -> dict[str, Any]:
    """The ``code`` block of a manifest: package name and version, git commit and dirty flag.

    The commit comes from ``git rev-parse HEAD`` and the flag from ``git status --porcelain
    --untracked-files=no``, both run in the package's source directory. Both are ``None`` outside a
    git checkout of this package (an installed wheel, or a venv inside some other repository); this
    never fails. Untracked files do not make the tree dirty (as in Sacred and GitPython).
    """
    from eaa_cli import __version__  # late: eaa_cli/__init__ may re-export this module

    info: dict[str, Any] = {
        "package": "eaa",
        "version": __version__,
        "git_commit": None,
        "git_dirty": None,
    }
    src = Path(__file__).resolve().parent
    top = _git(["rev-parse", "--show-toplevel"], src)
    if top is None:
        return info
    try:
        ours = (Path(top.strip()) / "eaa_cli" / "__init__.py").samefile(src / "__init__.py")
    except OSError:
        ours = False
    if not ours:
        return info
    commit = _git(["rev-parse", "--verify", "-q", "HEAD"], src)
    if commit and re.fullmatch(r"[0-9a-f]{40,64}", commit.strip()):
        info["git_commit"] = commit.strip()
    status = _git(["status", "--porcelain", "--untracked-files=no"], src)
    if status is not None:
        info["git_dirty"] = bool(status.strip())
    return info


def is_stale(manifest: Manifest) -> bool:
    """True when the code ``manifest``'s stage runs differs from the code that built it.

    Compares the manifest's ``code["source_sha256"]`` with
    :func:`eaa_cli.sources.stage_source_digest` of this installation. A manifest that records no
    digest (built before digests were recorded) counts as stale, as does one whose stage has no
    module here.
    """
    return manifest.code.get("source_sha256") != stage_source_digest(manifest.stage)


def built_by(manifest: Manifest) -> str:
    code = manifest.code
    commit = code.get("git_commit")
    where = f"commit {str(commit)[:10]}" if commit else "an unknown commit"
    return f"eaa {code.get('version')}, {where}"


UTC_FORMAT = "%Y-%m-%dT%H:%M:%SZ"
"""the format of a manifest's ``created_utc``"""


def utc_now() -> str:
    """The current UTC time as ``2026-12-13T13:40:00Z`` (informational; never enters an id)."""
    return _dt.datetime.now(_dt.timezone.utc).strftime(UTC_FORMAT)


# --- records --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Manifest:
    """What ``manifest.json`` holds: how an artefact was built and the sha256 of every payload file.

    ``names`` is not stored in the file (aliases can be re-pointed, manifests are immutable); the
    store fills it from ``<root>/.names/`` whenever it reads a manifest.
    """

    schema: str
    """manifest schema, ``"eaa.manifest/1"``"""
    id: str
    """12 lowercase hex characters (:func:`artifact_id`)"""
    kind: str
    """``"teacher"``, ``"tree"``, ``"run"``, ``"figure"``, ..."""
    stage: str
    """the stage that built it: ``"train-teacher"``, ``"distill"``, ``"import-legacy-teacher"``"""
    config: dict[str, Any]
    """the full resolved config, as plain JSON values"""
    inputs: list[str]
    """input artefact ids, in the stage's order (order carries meaning)"""
    outputs: dict[str, dict[str, Any]]
    """relative posix path -> ``{"sha256": hex, "bytes": int}``, sorted by path"""
    metrics: dict[str, Any]
    """summary metrics reported by the stage"""
    seed: int | None
    """the cell seed (``None`` for stages without randomness); also part of ``config``"""
    code: dict[str, Any]
    """``{"package", "version", "git_commit", "git_dirty"}`` (:func:`code_info`)"""
    libraries: dict[str, str | None]
    """Python and library versions (:func:`library_versions`)"""
    command: list[str]
    """argv of the command that built it (informational)"""
    created_utc: str
    """build time, ``YYYY-MM-DDTHH:MM:SSZ`` (informational)"""
    wall_time_s: float | None
    """build duration in seconds (informational)"""
    digest: dict[str, str] | None = None
    """``{"sha256": hex}`` of the canonical JSON of every other stored field, plus
    ``"hmac_sha256"`` when the store has a signing key (:meth:`expected_digest`); None in an
    ``eaa.manifest/1`` manifest"""
    names: tuple[str, ...] = ()
    """aliases pointing at this artefact, sorted (filled on read, not stored)"""
    cpu_time_s: float | None = None
    """CPU seconds the building process spent (informational; what :mod:`eaa_cli.sweep` prices
    from, since it does not grow when other work shares the CPU); ``None`` in a manifest written
    before it was recorded, and then not stored"""

    def _stored(self, fields: tuple[str, ...]) -> dict[str, Any]:
        out = {f: getattr(self, f) for f in fields}
        out.update({f: getattr(self, f) for f in OPTIONAL_FIELDS if getattr(self, f) is not None})
        return out

    def to_json(self) -> str:
        """The canonical JSON text stored in ``manifest.json`` (without ``names``)."""
        fields = MANIFEST_FIELDS if self.digest is not None else DIGESTED_FIELDS
        return canonical_json(self._stored(fields))

    def expected_digest(self, key: bytes | None = None) -> dict[str, str]:
        """The digest these fields should carry: their sha256, and their HMAC-SHA256 under
        ``key`` (a store's signing key) when one is given."""
        body = canonical_json(self._stored(DIGESTED_FIELDS)).encode("utf-8")
        out = {"sha256": hashlib.sha256(body).hexdigest()}
        if key is not None:
            out["hmac_sha256"] = hmac.new(key, body, hashlib.sha256).hexdigest()
        return out

    def expected_id(self) -> str:
        """The id its stage, config, inputs and code version give (:func:`artifact_id`)."""
        return artifact_id(self.stage, self.config, self.inputs, str(self.code.get("version")))

    @classmethod
    def from_json(cls, text: str) -> Manifest:
        """Parse ``manifest.json`` text.

        Raises
        ------
        ValueError
            The text is not JSON (``json.JSONDecodeError``) or not an ``eaa.manifest/1`` manifest.
        """
        data = json.loads(text)
        if not isinstance(data, dict):
            raise ValueError("not a JSON object")
        if data.get("schema") not in READABLE_SCHEMAS:
            raise ValueError(f"schema {data.get('schema')!r} is not {MANIFEST_SCHEMA!r}")
        fields = MANIFEST_FIELDS if data["schema"] == MANIFEST_SCHEMA else DIGESTED_FIELDS
        missing = [f for f in fields if f not in data]
        if missing:
            raise ValueError(f"missing field {missing[0]!r}")
        unknown = sorted(set(data) - set(fields) - set(OPTIONAL_FIELDS))
        if unknown:
            raise ValueError(f"unknown field {unknown[0]!r}")
        checks = {
            "id": isinstance(data["id"], str) and ID_RE.fullmatch(data["id"]) is not None,
            "kind": isinstance(data["kind"], str) and KIND_RE.fullmatch(data["kind"]) is not None,
            "stage": isinstance(data["stage"], str),
            "config": isinstance(data["config"], dict),
            "inputs": isinstance(data["inputs"], list)
            and all(isinstance(i, str) for i in data["inputs"]),
            "outputs": isinstance(data["outputs"], dict)
            and all(safe_relpath(p) and output_entry_ok(e) for p, e in data["outputs"].items()),
            "metrics": isinstance(data["metrics"], dict),
            "seed": data["seed"] is None
            or (isinstance(data["seed"], int) and not isinstance(data["seed"], bool)),
            "code": isinstance(data["code"], dict),
            "libraries": isinstance(data["libraries"], dict),
            "command": isinstance(data["command"], list),
            "created_utc": isinstance(data["created_utc"], str),
            "wall_time_s": data["wall_time_s"] is None
            or isinstance(data["wall_time_s"], (int, float)),
            "cpu_time_s": data.get("cpu_time_s") is None or is_real(data["cpu_time_s"]),
            "digest": "digest" not in fields
            or (
                isinstance(data["digest"], dict)
                and isinstance(data["digest"].get("sha256"), str)
                and all(isinstance(v, str) for v in data["digest"].values())
            ),
        }
        bad = [name for name, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"field {bad[0]!r} has an invalid value")
        data["outputs"] = {p: data["outputs"][p] for p in sorted(data["outputs"])}
        return cls(**data)


def output_entry_ok(entry: Any) -> bool:
    return (
        isinstance(entry, dict)
        and isinstance(entry.get("sha256"), str)
        and isinstance(entry.get("bytes"), int)
    )


def safe_relpath(relpath: Any) -> bool:
    """True for a relative posix path that stays inside its directory and is not the manifest."""
    if not isinstance(relpath, str) or not relpath or relpath.startswith("/"):
        return False
    parts = relpath.split("/")
    return all(p not in ("", ".", "..") for p in parts) and relpath != MANIFEST_FILE


@dataclass(frozen=True)
class VerifyResult:
    """The outcome of re-hashing one artefact against its manifest."""

    id: str
    """the artefact id (its directory name)"""
    kind: str
    """its kind (its parent directory name)"""
    path: Path
    """its directory"""
    missing: tuple[str, ...] = ()
    """output files listed in the manifest but absent"""
    mismatched: tuple[str, ...] = ()
    """output files whose size or sha256 differs from the manifest"""
    extra: tuple[str, ...] = ()
    """files present but not listed in the manifest"""
    error: str | None = None
    """why the manifest could not be read (then nothing else was checked)"""
    stale: bool | None = None
    """True when the code its stage runs has changed since it was built (:func:`is_stale`);
    ``None`` when unknown (an unreadable manifest, or one written before sources were recorded)"""
    kernels: str | None = None
    """the CPU kernels it was built with, when they differ from this process's (its numbers may
    not be reproducible here: :mod:`eaa_cli.numerics`); else ``None``"""

    @property
    def ok(self) -> bool:
        """True when the manifest reads and every file matches it exactly."""
        return self.error is None and not (self.missing or self.mismatched or self.extra)


@dataclass(frozen=True)
class LineageNode:
    """One artefact in a lineage tree, with its inputs as children (in the manifest's order)."""

    id: str
    """the artefact id"""
    kind: str | None
    """its kind (``None`` when missing or unreadable)"""
    stage: str | None
    """the stage that built it (``None`` when missing or unreadable)"""
    names: tuple[str, ...]
    """aliases pointing at it, sorted"""
    status: Literal["ok", "missing", "corrupt"]
    """``"missing"``: no such artefact in the store; ``"corrupt"``: its manifest cannot be read"""
    children: tuple[LineageNode, ...] = ()
    """its input artefacts"""


@dataclass(frozen=True)
class GcReport:
    """What :meth:`ArtifactStore.gc` removed (or, with ``dry_run``, would remove)."""

    dry_run: bool
    """True when nothing was actually removed"""
    artifacts: tuple[str, ...] = ()
    """ids of unreferenced artefacts (only with ``unnamed=True``)"""
    tmp: tuple[str, ...] = ()
    """entries of ``.tmp/`` left by crashed builds"""
    locks: tuple[str, ...] = ()
    """lock files in ``.locks/`` not held by any process"""
    aliases: tuple[str, ...] = ()
    """alias names whose target artefact does not exist"""
    scratch: tuple[str, ...] = ()
    """``.scratch/`` dirs of artefacts that are finished (or removed by this gc), and of unfinished
    builds whose sealed checkpoints are damaged"""
    bytes_freed: int = 0
    """total size of the removed files, in bytes"""

    @property
    def n_removed(self) -> int:
        """Number of removed entries of every sort."""
        return sum(
            len(x) for x in (self.artifacts, self.tmp, self.locks, self.aliases, self.scratch)
        )

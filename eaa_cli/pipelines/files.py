"""Pipeline files: where they are, how they are read and validated, and the stages a cell runs.

A pipeline file (``pipelines/figN.toml``; the format is documented in ``pipelines/README.md``)
declares a figure's panels. Each panel draws series of advised (``advise``) or transfer
(``transfer``) runs, and the runs come from teacher and tree cells that several figures share
(declared once, in ``shared.toml``); a ``transfer`` run of method ``continue`` reads a source
``advise`` run, which is a cell of its own, and an ``advise`` run of method ``ltt`` reads a
Learn to Teach teacher (a ``train-ltt`` cell declared in ``[ltts.NAME]``). Any value may
depend on the scale (``{ paper = 16000, quick = 3000 }``); the scales are declared in
``scales.toml``.

- :func:`resolve_pipeline` finds a figure id's file (``$EAA_PIPELINES``, ``./pipelines``, the
  checkout's);
- :func:`load_pipeline` reads and validates a file (one-line errors naming file, key and fix);
- :data:`STAGES` names the stages a cell can run, and :func:`make_config` builds a stage's
  config from a cell's plain values.

Reads: pipeline and scale files. Writes: nothing.
"""

from __future__ import annotations

import dataclasses
import difflib
import os
import types
import typing
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from eaa_cli.errors import ConfigError, DependencyMissingError, EaaError, UnknownNameError
from eaa_cli.registry import Registry

try:  # Python >= 3.11; on 3.10 the tomli backport reads the same files
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    tomllib = None  # type: ignore[assignment]

__all__ = [
    "SCHEMA",
    "SCALES_FILE",
    "PAPER_FIGURES",
    "STAGES",
    "StageSpec",
    "Pipeline",
    "TEACHER_KEYS",
    "FROM_TEACHER_KEYS",
    "STUDENT_KEYS",
    "SERIES_KEYS",
    "pipeline_dirs",
    "pipeline_registry",
    "resolve_pipeline",
    "load_scales",
    "load_pipeline",
    "at_scale",
    "make_config",
]

SCHEMA = "eaa.pipeline/1"
"""The ``schema`` value a pipeline file may declare (the only one this module reads)."""
SCALES_FILE = "scales.toml"
"""The scale profiles, beside the pipeline files."""
_NOT_FIGURES = {SCALES_FILE, "shared.toml"}
PAPER_FIGURES: dict[str, str] = {
    "fig4": "EAA vs AA with four heuristics on Pac-Man, HFO, USAR 4-room and 14-room",
    "fig5": "EAA-Median vs memory-based advice reuse and Learn to Teach",
    "fig6": "transfer 4-room no rubble -> rubble: EAA vs Scratch, NN Tns., NN Pre.; Always Accept",
    "fig7": "no teacher in the target: EAA with and without reflection",
}
"""The paper's figures (DESIGN.md §8) and what they show; each has ``pipelines/<id>.toml``."""


# --- stages a cell can run ------------------------------------------------------------------------


@dataclass(frozen=True)
class StageSpec:
    """A stage a pipeline cell may name: its artefact kind, config class and how to run it."""

    name: str
    """the stage name in manifests and pipeline files ("train-teacher", "distill", "advise")"""
    kind: str
    """the artefact kind it writes"""
    config_cls: Callable[[], type]
    """returns the stage's config dataclass (imported on first use)"""
    inputs: tuple[str, ...]
    """the kinds of its input artefacts, in order (a trailing optional one ends with "?")"""


def _train_teacher_cls() -> type:
    from eaa_cli.stages.train_teacher import TrainTeacherConfig

    return TrainTeacherConfig


def _distill_cls() -> type:
    from eaa_cli.stages.distill import DistillConfig

    return DistillConfig


def _advise_cls() -> type:
    from eaa_cli.stages.advise import AdviseConfig

    return AdviseConfig


def _transfer_cls() -> type:
    from eaa_cli.stages.transfer import TransferConfig

    return TransferConfig


def _ltt_cls() -> type:
    from eaa_cli.stages.train_ltt import LttConfig

    return LttConfig


STAGES: Registry[StageSpec] = Registry("stage")
"""The stages a cell can run. A stage that is not here makes its cells "missing" when they say
what they need (``needs = "#N ..."``), else invalid."""
STAGES.register("train-teacher", StageSpec("train-teacher", "teacher", _train_teacher_cls, ()))
STAGES.register("distill", StageSpec("distill", "tree", _distill_cls, ("teacher",)))
# method ltt also reads its Learn to Teach teacher, last
STAGES.register("advise", StageSpec("advise", "run", _advise_cls, ("teacher", "tree?", "ltt?")))
STAGES.register("train-ltt", StageSpec("train-ltt", "ltt", _ltt_cls, ("teacher",)))
# method continue reads one source run (an EAA advise run) instead of a teacher and a tree
STAGES.register("transfer", StageSpec("transfer", "run", _transfer_cls, ("teacher", "tree?")))


# --- pipeline files: locating, loading, validating ------------------------------------------------


def pipeline_dirs() -> list[Path]:
    """Where figure ids are looked up: ``$EAA_PIPELINES``, ``./pipelines``, the checkout's."""
    dirs = []
    if os.environ.get("EAA_PIPELINES"):
        dirs.append(Path(os.environ["EAA_PIPELINES"]))
    dirs.append(Path("pipelines"))
    dirs.append(Path(__file__).resolve().parents[2] / "pipelines")
    out: list[Path] = []
    for d in dirs:
        if d.is_dir() and not any(d.resolve() == o.resolve() for o in out):
            out.append(d)
    return out


def pipeline_registry() -> Registry[Path]:
    """Figure id -> pipeline file, for every ``*.toml`` figure file in :func:`pipeline_dirs`."""
    found: Registry[Path] = Registry("figure")
    for d in pipeline_dirs():
        for path in sorted(d.glob("*.toml")):
            if path.name not in _NOT_FIGURES and path.stem not in found:
                found.register(path.stem, path)
    return found


def resolve_pipeline(ref: str | os.PathLike[str]) -> Path:
    """The pipeline file named by ``ref``: an existing path, or a figure id such as ``fig4``.

    Raises
    ------
    UnknownNameError
        ``ref`` is neither a file nor a known figure id (the message lists them).
    """
    path = Path(ref)
    if path.is_file():
        return path
    figures = pipeline_registry()
    if str(ref) in figures:
        return figures.get(str(ref))
    where = ", ".join(str(d) for d in pipeline_dirs()) or "./pipelines (absent)"
    close = difflib.get_close_matches(str(ref), figures.names(), n=1)
    hint = f" Did you mean {close[0]!r}?" if close else ""
    raise UnknownNameError(
        f"no pipeline file or figure {str(ref)!r}.{hint} Figures in {where}: "
        f"{', '.join(figures.names()) or 'none'}; or pass a path to a .toml file"
    )


def _read_toml(path: Path) -> dict[str, Any]:
    reader = tomllib
    if reader is None:  # pragma: no cover - Python 3.10
        try:
            import tomli as reader  # type: ignore[no-redef]
        except ModuleNotFoundError:
            raise DependencyMissingError(
                "reading pipeline files on Python 3.10 needs tomli; `pip install tomli`"
            ) from None
    try:
        with path.open("rb") as fh:
            return reader.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file; check the path or the 'include' list") from None
    except reader.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML ({exc}); fix the syntax there") from None


def load_scales(directory: str | os.PathLike[str]) -> dict[str, str]:
    """The scale profiles of ``<directory>/scales.toml``: name -> description.

    Raises
    ------
    ConfigError
        The file is missing, not TOML, or a profile is not a table with a ``description``.
    """
    path = Path(directory) / SCALES_FILE
    doc = _read_toml(path)
    scales = {}
    for name, body in doc.items():
        if not isinstance(body, dict) or not isinstance(body.get("description"), str):
            raise ConfigError(
                f"{path}: [{name}] must be a table with a 'description' string; "
                f'add description = "..." under [{name}]'
            )
        scales[name] = body["description"]
    if not scales:
        raise ConfigError(f'{path}: declares no scale; add e.g. [paper] description = "..."')
    return scales


_FIGURE_KEYS = {
    "id": str,
    "title": str,
    "caption": str,
    "columns": int,
    "curve": str,
    "smooth": int,
    "split_at_exhaustion": bool,
    "mark_exhaustion": bool,
    "band": bool,
    "x_label": str,
    "y_label": str,
}
TEACHER_KEYS = {"needs"}
"""the structural keys of ``[teachers.NAME]`` (the others are ``TrainTeacherConfig`` fields)"""
FROM_TEACHER_KEYS = {"teacher", "needs"}
"""the structural keys of a cell built from one teacher: ``[trees.NAME]``, ``[ltts.NAME]``"""
_SOURCE_KEYS = {"source", "source_episodes"}
"""transfer, method continue: the source EAA run's advise settings, and its episodes"""
STUDENT_KEYS = {"teacher", "tree", "ltt", "seeds", "needs", "stage"} | _SOURCE_KEYS
"""the structural keys of ``[students.NAME]`` (the others are the run stage's config fields)"""
_PANEL_KEYS = {"title", "students", "per_heuristic", "series", "needs"}
SERIES_KEYS = {"label", "method", "heuristic", "heuristics", "aggregate", "needs", "stage"}
SERIES_KEYS |= {"teacher", "tree", "ltt", "seeds"} | _SOURCE_KEYS
"""the structural keys of a panel's series (the others are the run stage's config fields)"""
_CURVES = ("deployed", "policy")
_AGGREGATES = ("median",)


@dataclass(frozen=True)
class Pipeline:
    """A loaded, validated pipeline file (values may still be scale tables).

    ``teachers``, ``trees``, ``ltts`` and ``students`` hold the declarations of this file and of
    the files it includes; ``panels`` are this file's. Scale tables are resolved by :func:`plan`.
    """

    path: Path
    """the file, as given"""
    scales: dict[str, str]
    """the scale profiles (name -> description) of the file's directory"""
    figure: dict[str, Any]
    """the ``[figure]`` table"""
    teachers: dict[str, dict[str, Any]]
    trees: dict[str, dict[str, Any]]
    students: dict[str, dict[str, Any]]
    panels: tuple[dict[str, Any], ...]
    origins: dict[tuple[str, str], Path] = field(default_factory=dict)
    """(table, name) -> the file that declared it"""
    ltts: dict[str, dict[str, Any]] = field(default_factory=dict)
    """the ``[ltts.NAME]`` Learn to Teach teachers (``train-ltt`` cells)"""

    @property
    def id(self) -> str:
        """The figure id (``[figure] id``; defaults to the file's stem)."""
        return str(self.figure.get("id", self.path.stem))


def _is_scale_table(value: Any, scales: Mapping[str, str]) -> bool:
    return isinstance(value, dict) and bool(value) and all(k in scales for k in value)


def _check_scale_keys(value: Any, where: str, scales: Mapping[str, str]) -> None:
    """Refuse a table that looks like a scale table but names an undeclared scale."""
    if not isinstance(value, dict) or not value:
        return
    known = [k for k in value if k in scales]
    unknown = [k for k in value if k not in scales]
    if known and unknown:
        close = difflib.get_close_matches(unknown[0], list(scales), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ConfigError(
            f"{where} has scale {unknown[0]!r}{hint}, which {SCALES_FILE} does not declare; "
            f"use one of {', '.join(scales)}"
        )
    for k, v in value.items():
        _check_scale_keys(v, f"{where}.{k}", scales)


def _unknown_key(where: str, key: str, valid: Iterable[str]) -> ConfigError:
    valid = sorted(valid)
    close = difflib.get_close_matches(key, valid, n=1)
    hint = f" Did you mean {close[0]!r}?" if close else ""
    return ConfigError(
        f"{where} has unknown key {key!r}.{hint} Valid keys: {', '.join(valid)}; fix or remove it"
    )


def _config_fields(stage: str) -> set[str] | None:
    """The config field names of a registered stage (None for a stage that does not exist)."""
    if stage not in STAGES:
        return None
    return {f.name for f in dataclasses.fields(STAGES.get(stage).config_cls())}


def _check_keys(
    table: Mapping[str, Any], where: str, structural: set[str], stage: str | None
) -> None:
    config = _config_fields(stage) if stage is not None else set()
    for key in table:
        if key in structural:
            continue
        if config is None:  # a stage that does not exist yet: its keys cannot be checked
            continue
        if key not in config:
            raise _unknown_key(where, key, structural | config)


def _check_type(value: Any, kind: type, where: str, scales: Mapping[str, str]) -> None:
    values = value.values() if _is_scale_table(value, scales) else [value]
    for v in values:
        ok = isinstance(v, kind) and not (kind is int and isinstance(v, bool))
        if not ok:
            raise ConfigError(f"{where} must be a {kind.__name__}; got {v!r}; fix its value")


def _check_seeds(value: Any, where: str, scales: Mapping[str, str]) -> None:
    for v in value.values() if _is_scale_table(value, scales) else [value]:
        if isinstance(v, int) and not isinstance(v, bool) and v >= 1:
            continue
        if (
            isinstance(v, list)
            and v
            and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in v)
            and len(set(v)) == len(v)
        ):
            continue
        raise ConfigError(
            f"{where} must be a count >= 1 (seeds 0..n-1) or a list of distinct ints >= 0; "
            f"got {v!r}"
        )


def _check_ref(value: Any, where: str, declared: Mapping[str, Any], table: str) -> None:
    if not isinstance(value, str) or value not in declared:
        names = ", ".join(declared) or "none"
        close = difflib.get_close_matches(str(value), list(declared), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ConfigError(
            f"{where} = {value!r} names no [{table}.{value}]{hint}; declared: {names}"
        )


def _check_source(table: Mapping[str, Any], where: str, stage: str) -> None:
    """``source`` / ``source_episodes`` belong to transfer cells; ``source`` holds advise keys."""
    given = [k for k in ("source", "source_episodes") if k in table]
    if not given:
        return
    if stage != "transfer":
        raise ConfigError(
            f"{where} has {given[0]!r}, which only stage 'transfer' (method 'continue') reads; "
            f'remove it or set stage = "transfer"'
        )
    source = table.get("source", {})
    if not isinstance(source, dict):
        raise ConfigError(
            f"{where} source must be a table of advise settings, e.g. "
            'source = { heuristic = "early" }'
        )
    for key in ("method", "seed"):
        if key in source:
            raise ConfigError(
                f"{where} source.{key} is fixed (the source run is EAA with the cell's seed); "
                "remove it"
            )
    if "episodes" in source and "source_episodes" in table:
        raise ConfigError(f"{where} gives the source episodes twice; keep source_episodes")
    _check_keys(source, f"{where} source", set(), "advise")


def load_pipeline(path: str | os.PathLike[str]) -> Pipeline:
    """Read and validate a pipeline file (and the files its ``include`` list names).

    Checks the structure: known keys (a stage's config fields are checked against its config
    class), types, references between teachers, trees, students and panels, and scale names.
    Values a stage validates itself (a negative budget) are reported per cell by :func:`plan`.

    Raises
    ------
    ConfigError
        One line naming the file, the key and the fix.
    """
    path = Path(path)
    scales = load_scales(path.parent)
    doc = _read_toml(path)
    teachers: dict[str, dict[str, Any]] = {}
    trees: dict[str, dict[str, Any]] = {}
    ltts: dict[str, dict[str, Any]] = {}
    students: dict[str, dict[str, Any]] = {}
    origins: dict[tuple[str, str], Path] = {}
    top = {"schema", "include", "figure", "teachers", "trees", "ltts", "students", "panels"}

    def absorb(source: Path, body: dict[str, Any], seen: tuple[Path, ...]) -> None:
        for key in body:
            if key not in top:
                raise _unknown_key(f"{source}:", key, top)
        if body.get("schema", SCHEMA) != SCHEMA:
            raise ConfigError(
                f"{source}: schema {body['schema']!r} is not {SCHEMA!r}; this eaa reads "
                f'schema = "{SCHEMA}"'
            )
        includes = body.get("include", [])
        if not isinstance(includes, list) or not all(isinstance(i, str) for i in includes):
            raise ConfigError(f"{source}: 'include' must be a list of file names; got {includes!r}")
        for name in includes:
            inc = source.parent / name
            if inc.resolve() in [s.resolve() for s in seen]:
                raise ConfigError(f"{source}: include {name!r} is circular; remove it")
            absorb(inc, _read_toml(inc), (*seen, inc))
        for table, store in (
            ("teachers", teachers),
            ("trees", trees),
            ("ltts", ltts),
            ("students", students),
        ):
            decls = body.get(table, {})
            if not isinstance(decls, dict):
                raise ConfigError(f"{source}: [{table}] must be a table of named tables")
            for name, decl in decls.items():
                if not isinstance(decl, dict):
                    raise ConfigError(f"{source}: [{table}.{name}] must be a table")
                if name in store:
                    first = origins[(table, name)]
                    raise ConfigError(
                        f"{source}: [{table}.{name}] is already declared in {first}; rename one"
                    )
                store[name] = decl
                origins[(table, name)] = source

    absorb(path, doc, (path,))

    # --- shared declarations
    for name, decl in teachers.items():
        where = f"{origins[('teachers', name)]}: [teachers.{name}]"
        _check_keys(decl, where, TEACHER_KEYS, "train-teacher")
        if "env" not in decl:
            raise ConfigError(f"{where} has no 'env'; add env = \"usar-4room\" (eaa envs list)")
        _check_scale_keys(decl, where, scales)
    for table, decls, stage in (("trees", trees, "distill"), ("ltts", ltts, "train-ltt")):
        for name, decl in decls.items():
            where = f"{origins[(table, name)]}: [{table}.{name}]"
            _check_keys(decl, where, FROM_TEACHER_KEYS, stage)
            _check_ref(decl.get("teacher"), f"{where} teacher", teachers, "teachers")
            _check_scale_keys(decl, where, scales)
    for name, decl in students.items():
        where = f"{origins[('students', name)]}: [students.{name}]"
        stage = decl.get("stage", "advise")
        _check_keys(decl, where, STUDENT_KEYS, stage)
        _check_ref(decl.get("teacher"), f"{where} teacher", teachers, "teachers")
        if "tree" in decl:
            _check_ref(decl["tree"], f"{where} tree", trees, "trees")
        if "ltt" in decl:
            _check_ref(decl["ltt"], f"{where} ltt", ltts, "ltts")
        if "seeds" in decl:
            _check_seeds(decl["seeds"], f"{where} seeds", scales)
        _check_source(decl, where, stage)
        _check_scale_keys(decl, where, scales)

    # --- the figure and its panels
    figure = doc.get("figure", {})
    if not isinstance(figure, dict):
        raise ConfigError(f"{path}: [figure] must be a table")
    for key, value in figure.items():
        if key not in _FIGURE_KEYS:
            raise _unknown_key(f"{path}: [figure]", key, _FIGURE_KEYS)
        _check_type(value, _FIGURE_KEYS[key], f"{path}: [figure] {key}", scales)
    for key, minimum in (("columns", 1), ("smooth", 0)):
        for v in _scale_values(figure.get(key), scales):
            if v < minimum:
                raise ConfigError(f"{path}: [figure] {key} must be an int >= {minimum}; got {v}")
    for v in _scale_values(figure.get("curve"), scales):
        if v not in _CURVES:
            raise ConfigError(
                f"{path}: [figure] curve must be one of {', '.join(_CURVES)}; got {v!r}"
            )
    panels = doc.get("panels", [])
    if not isinstance(panels, list) or not panels:
        raise ConfigError(f'{path}: no [[panels]]; add at least one with title = "..."')
    for i, panel in enumerate(panels, 1):
        where = f"{path}: [[panels]] #{i}"
        if not isinstance(panel, dict):
            raise ConfigError(f"{where} must be a table")
        for key in panel:
            if key not in _PANEL_KEYS:
                raise _unknown_key(where, key, _PANEL_KEYS)
        if "students" in panel:
            _check_ref(panel["students"], f"{where} students", students, "students")
        if "per_heuristic" in panel:
            ph = panel["per_heuristic"]
            if not isinstance(ph, list) or not ph or not all(isinstance(h, str) for h in ph):
                raise ConfigError(f"{where} per_heuristic must be a list of heuristic names")
        series = panel.get("series", [])
        if not isinstance(series, list):
            raise ConfigError(f"{where} series must be a list of tables")
        if not series and "needs" not in panel:
            raise ConfigError(f'{where} has no series; add series = [{{ method = "eaa" }}]')
        for j, s in enumerate(series, 1):
            swhere = f"{where} series #{j}"
            if not isinstance(s, dict):
                raise ConfigError(f"{swhere} must be a table")
            preset = students.get(panel.get("students", ""), {})
            stage = s.get("stage", preset.get("stage", "advise"))
            _check_keys(s, swhere, SERIES_KEYS, stage)
            if "students" not in panel and "teacher" not in s and "needs" not in s:
                raise ConfigError(
                    f'{swhere} has no teacher: set students = "..." on the panel or '
                    f'teacher = "..." on the series'
                )
            if "teacher" in s:
                _check_ref(s["teacher"], f"{swhere} teacher", teachers, "teachers")
            if "tree" in s:
                _check_ref(s["tree"], f"{swhere} tree", trees, "trees")
            if "ltt" in s:
                _check_ref(s["ltt"], f"{swhere} ltt", ltts, "ltts")
            if "seeds" in s:
                _check_seeds(s["seeds"], f"{swhere} seeds", scales)
            _check_source(s, swhere, stage)
            if "aggregate" in s and s["aggregate"] not in _AGGREGATES:
                raise ConfigError(
                    f"{swhere} aggregate must be one of {', '.join(_AGGREGATES)}; "
                    f"got {s['aggregate']!r}"
                )
            if "aggregate" in s and not isinstance(s.get("heuristics"), list):
                raise ConfigError(
                    f'{swhere} aggregate needs heuristics = ["early", ...] to aggregate over'
                )
            if "heuristics" in s and "aggregate" not in s:
                raise ConfigError(
                    f'{swhere} has heuristics but no aggregate; add aggregate = "median", or '
                    "declare one series per heuristic"
                )
            if "heuristic" in s and "heuristics" in s:
                raise ConfigError(f"{swhere} has both heuristic and heuristics; keep one")
            _check_scale_keys(s, swhere, scales)
    return Pipeline(
        path=path,
        scales=scales,
        figure=figure,
        teachers=teachers,
        trees=trees,
        students=students,
        panels=tuple(panels),
        origins=origins,
        ltts=ltts,
    )


def _scale_values(value: Any, scales: Mapping[str, str]) -> list[Any]:
    if value is None:
        return []
    return list(value.values()) if _is_scale_table(value, scales) else [value]


_UNSET = object()


def at_scale(value: Any, scale: str, scales: Mapping[str, str]) -> Any:
    """``value`` at ``scale``: scale tables picked, and keys whose table lacks ``scale`` dropped."""
    if _is_scale_table(value, scales):
        return at_scale(value[scale], scale, scales) if scale in value else _UNSET
    if isinstance(value, dict):
        out = {k: at_scale(v, scale, scales) for k, v in value.items()}
        return {k: v for k, v in out.items() if v is not _UNSET}
    if isinstance(value, list):
        return [at_scale(v, scale, scales) for v in value]
    return value


# --- stage configs from a cell's plain values -----------------------------------------------------


def _float_field(hint: Any) -> bool:
    if hint is float:
        return True
    return float in typing.get_args(hint)


def make_config(cls: type, values: Mapping[str, Any], where: str) -> Any:
    """``cls(**values)`` with nested config dataclasses built from tables and ints in float fields
    made floats (so a TOML ``threshold = 2`` hashes like the CLI's ``--threshold 2``).

    A table for a nested config changes only the fields it names: the others keep the values
    ``cls`` gives that config without the table (``advise``'s ``coma`` table starts from
    ``ADVISED_COMA``, a transfer cell's from its method's), as ``--set coma.x=...`` does."""
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    kwargs = {}
    nested: dict[str, tuple[type, Mapping[str, Any]]] = {}
    for key, value in values.items():
        if key not in names:
            close = difflib.get_close_matches(key, names, n=1)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            raise ConfigError(
                f"unknown option {key!r} for {where}.{hint} Valid: {', '.join(names)}"
            )
        hint_type = hints.get(key)
        if typing.get_origin(hint_type) in (typing.Union, types.UnionType):  # X | None
            inner = [a for a in typing.get_args(hint_type) if a is not type(None)]
            hint_type = inner[0] if len(inner) == 1 else hint_type
        if dataclasses.is_dataclass(hint_type) and isinstance(value, dict):
            nested[key] = (hint_type, value)  # type: ignore[assignment]
            continue
        if _float_field(hint_type) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        kwargs[key] = value
    if nested:
        base = _build(cls, kwargs, where)  # the nested configs cls picks (per method, too)
        for key, (sub, table) in nested.items():
            default = getattr(base, key)
            is_config = dataclasses.is_dataclass(default) and not isinstance(default, type)
            start = dataclasses.asdict(default) if is_config else {}
            kwargs[key] = make_config(sub, {**start, **table}, f"{where}.{key}")
    return _build(cls, kwargs, where)


def _build(cls: type, kwargs: Mapping[str, Any], where: str) -> Any:
    try:
        return cls(**kwargs)
    except EaaError:
        raise
    except (TypeError, ValueError) as exc:  # a wrong type the config does not check itself
        raise ConfigError(f"{where}: {exc}") from None

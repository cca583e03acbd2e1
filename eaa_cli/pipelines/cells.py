"""Cells: a figure's pipelines expanded at one scale into the artefacts to build, with their ids.

:func:`plan` expands pipelines at one scale into cells (teachers → trees and LtT teachers →
advised runs → transfer runs), computes every cell's artefact id up front (the same function of
config and input ids the store uses; for transfer runs the stage's own ``transfer_store_config``,
for LtT teachers ``ltt_store_config``), and marks each cell finished, to do, missing (its env,
method or stage does not exist yet: "needs #9") or invalid (a bad value; the cells that depend
on it are blocked). The figures read their runs through the same plan
(:mod:`eaa_cli.stages.figures`); :mod:`eaa_cli.sweep` builds the cells still to do.

Reads: pipeline files (:mod:`eaa_cli.pipelines.files`) and which ids the store holds. Writes:
nothing.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, Literal

from eaa_cli import __version__
from eaa_cli.errors import ConfigError, EaaError
from eaa_cli.pipelines.files import (
    FROM_TEACHER_KEYS,
    SCALES_FILE,
    SERIES_KEYS,
    STAGES,
    STUDENT_KEYS,
    TEACHER_KEYS,
    Pipeline,
    at_scale,
    load_pipeline,
    make_config,
)
from eaa_cli.store import ArtifactStore, artifact_id, canonical_json

__all__ = [
    "CellStatus",
    "Cell",
    "PlannedCell",
    "SeriesPlan",
    "PanelPlan",
    "FigurePlan",
    "Plan",
    "plan",
]

CellStatus = Literal["finished", "todo", "missing", "invalid", "blocked"]

_TREELESS_TRANSFER = ("scratch", "nn-transfer", "nn-pretrain")
"""Transfer methods that read no tree: their cells take only the teacher (as ``eaa transfer``
without ``--tree``), whatever tree the panel's students name."""


def _treeless_advise(method: str | None, teacher_mode: str) -> bool:
    """True for the advise cells that read no tree: the methods that take none
    (``Method.takes_tree`` is False: the baselines of Fig. 5, ``none``), and AA unless its tree
    advises (``teacher_mode = "tree"``): with the teacher's network advising, AA never reads it.

    Their cells take only the teacher, as ``eaa advise --method M`` without ``--tree``, so a run
    built by hand is the sweep's cell, and a new tree does not rebuild runs that never read it.
    An unknown method keeps its tree (the cell is reported unavailable).
    """
    from eaa_cli.advising.student import METHODS

    if method is None or method not in METHODS:
        return False
    m = METHODS.get(method)
    if not m.takes_tree:
        return True
    return not m.uses_tree and teacher_mode != "tree"


# --- cells ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Cell:
    """One artefact to build: a stage, its config (plain JSON) and the cells it reads."""

    key: str
    """a content key (stage, config, dependency keys); identical declarations share it"""
    name: str
    """readable name, e.g. "run usar-4room eaa-early s0" (the first declaration's)"""
    stage: str
    config: dict[str, Any]
    """keyword arguments of the stage's config class"""
    deps: tuple[str, ...]
    """keys of the input cells, in the stage's input order"""
    needs: str | None = None
    """what the pipeline says the cell needs when it cannot be built yet (e.g. "#9 ...")"""
    alias: str | None = None
    """the store alias the sweep gives its artefact"""
    unbuildable: str | None = None
    """why the declaration cannot become a cell as written (e.g. method ltt without an LtT
    teacher); it is then missing (with ``needs``) or invalid"""

    @property
    def kind(self) -> str:
        """The artefact kind (``teacher``, ``tree``, ``run``)."""
        if self.stage in STAGES:
            return STAGES.get(self.stage).kind
        return "run"


@dataclass
class PlannedCell:
    """A cell and what :func:`plan` found out about it."""

    cell: Cell
    status: CellStatus
    id: str | None = None
    """the predicted artefact id (None when missing, invalid or blocked)"""
    reason: str | None = None
    """why it is missing, invalid or blocked"""
    estimate_s: float | None = None
    """predicted build time of a cell to do (single core)"""
    estimate_source: str | None = None
    """"store" (comparable finished cells) or "table" (:data:`RATES`)"""
    doc: dict[str, Any] | None = None
    """the config as the stage will store it in the manifest (hashed into the id)"""
    figures: list[str] = field(default_factory=list)
    """the figures that use it"""


@dataclass(frozen=True)
class SeriesPlan:
    """One curve of a panel: its run cells by heuristic (one per seed)."""

    label: str
    method: str | None
    aggregate: str | None
    cells: dict[str, tuple[str, ...]]
    """heuristic -> cell keys, in seed order"""
    needs: str | None = None


@dataclass(frozen=True)
class PanelPlan:
    """One subplot: a title and its series."""

    title: str
    series: tuple[SeriesPlan, ...]
    needs: str | None = None
    """set when the whole panel is declared as needing something (no cells)"""


@dataclass(frozen=True)
class FigurePlan:
    """A figure at one scale: settings resolved, panels expanded."""

    id: str
    path: Path
    scale: str
    settings: dict[str, Any]
    """the resolved ``[figure]`` table"""
    panels: tuple[PanelPlan, ...]


@dataclass
class Plan:
    """The cells of one or more figures at one scale, in dependency order."""

    scale: str
    cells: dict[str, PlannedCell]
    """cell key -> planned cell, teachers first, then trees, then runs (declaration order)"""
    figures: list[FigurePlan]

    def by_status(self, status: CellStatus) -> list[PlannedCell]:
        """The cells with this status, in plan order."""
        return [c for c in self.cells.values() if c.status == status]

    def counts(self) -> dict[str, int]:
        """Number of cells per status."""
        out = {s: 0 for s in ("finished", "todo", "missing", "invalid", "blocked")}
        for c in self.cells.values():
            out[c.status] += 1
        return out


def _cell_key(stage: str, config: Mapping[str, Any], deps: Sequence[str]) -> str:
    text = canonical_json({"stage": stage, "config": config, "deps": list(deps)})
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _seeds(value: Any) -> list[int]:
    return list(range(value)) if isinstance(value, int) else list(value)


def _split(decl: Mapping[str, Any], structural: set[str]) -> tuple[dict[str, Any], dict[str, Any]]:
    config = {k: v for k, v in decl.items() if k not in structural}
    meta = {k: v for k, v in decl.items() if k in structural}
    return config, meta


class _Expander:
    """Turns resolved declarations into cells, sharing identical ones."""

    def __init__(self, scale: str) -> None:
        self.scale = scale
        self.cells: dict[str, Cell] = {}
        self.figures_of: dict[str, list[str]] = {}

    def add(self, cell: Cell, figure: str) -> str:
        if cell.key not in self.cells:
            self.cells[cell.key] = cell
        users = self.figures_of.setdefault(cell.key, [])
        if figure not in users:
            users.append(figure)
        return cell.key

    def teacher(self, pipe: Pipeline, name: str, figure: str) -> str:
        decl = at_scale(pipe.teachers[name], self.scale, pipe.scales)
        config, meta = _split(decl, TEACHER_KEYS)
        key = _cell_key("train-teacher", config, ())
        cell = Cell(
            key=key,
            name=f"teacher {name}",
            stage="train-teacher",
            config=config,
            deps=(),
            needs=meta.get("needs"),
            alias=f"{self.scale}-teacher-{name}",
        )
        return self.add(cell, figure)

    def tree(self, pipe: Pipeline, name: str, figure: str) -> str:
        return self._from_teacher(pipe, pipe.trees[name], name, figure, "tree")

    def ltt(self, pipe: Pipeline, name: str, figure: str) -> str:
        return self._from_teacher(pipe, pipe.ltts[name], name, figure, "ltt")

    def _from_teacher(
        self,
        pipe: Pipeline,
        declared: Mapping[str, Any],
        name: str,
        figure: str,
        kind: Literal["tree", "ltt"],
    ) -> str:
        """A cell built from one teacher cell: a ``[trees]`` (distill) or ``[ltts]`` (train-ltt)
        declaration."""
        stage = "distill" if kind == "tree" else "train-ltt"
        decl = at_scale(declared, self.scale, pipe.scales)
        config, meta = _split(decl, FROM_TEACHER_KEYS)
        teacher_key = self.teacher(pipe, decl["teacher"], figure)
        key = _cell_key(stage, config, (teacher_key,))
        cell = Cell(
            key=key,
            name=f"{kind} {name}",
            stage=stage,
            config=config,
            deps=(teacher_key,),
            needs=meta.get("needs"),
            alias=f"{self.scale}-{kind}-{name}",
        )
        return self.add(cell, figure)

    def series(
        self,
        pipe: Pipeline,
        panel: Mapping[str, Any],
        raw: Mapping[str, Any],
        heuristic: str | None,
        figure: str,
    ) -> SeriesPlan:
        preset_name = panel.get("students")
        preset = (
            at_scale(pipe.students[preset_name], self.scale, pipe.scales) if preset_name else {}
        )
        s = at_scale(dict(raw), self.scale, pipe.scales)
        merged_needs = s.get("needs", preset.get("needs"))
        stage = s.get("stage", preset.get("stage", "advise"))
        teacher = s.get("teacher", preset.get("teacher"))
        tree = s.get("tree", preset.get("tree"))
        ltt = s.get("ltt", preset.get("ltt"))
        seeds = _seeds(s.get("seeds", preset.get("seeds", 1)))
        base, _ = _split(preset, STUDENT_KEYS)
        own, _ = _split(s, SERIES_KEYS)
        method = s.get("method")
        run_method = method if method is not None else base.get("method")
        continues = stage == "transfer" and run_method == "continue"
        source = {
            **preset.get("source", {}),
            **s.get("source", {}),
        }
        source_episodes = s.get("source_episodes", preset.get("source_episodes"))
        if source_episodes is not None:
            source["episodes"] = source_episodes
        heuristics = list(s["heuristics"]) if "heuristics" in s else None
        if heuristics is None:
            h = s.get("heuristic", heuristic)
            heuristics = [h] if h is not None else [None]
        label = str(s.get("label") or _default_label(method, heuristics[0]))
        label = _fill(label, s.get("heuristic", heuristic))
        cells: dict[str, tuple[str, ...]] = {}
        deps: list[str] = []
        if teacher is not None:
            deps.append(self.teacher(pipe, teacher, figure))
        treeless = (stage == "transfer" and run_method in _TREELESS_TRANSFER) or (
            stage == "advise"
            and _treeless_advise(
                run_method, str(own.get("teacher_mode", base.get("teacher_mode", "network")))
            )
        )
        if tree is not None and not treeless:
            deps.append(self.tree(pipe, tree, figure))
        learned = stage == "advise" and run_method == "ltt"
        unbuildable = None
        if learned and ltt is not None:  # the run's last input: its LtT teacher
            deps.append(self.ltt(pipe, ltt, figure))
        elif learned:
            unbuildable = (
                "method 'ltt' reads a Learn to Teach teacher; add ltt = \"NAME\" (an [ltts] "
                "name) to the series or its students"
            )
        tag = canonical_json(own) if own else ""
        who = preset_name or teacher or ""
        for h in heuristics:
            keys = []
            for seed in seeds:
                config = {**base, **own, "seed": seed}
                if method is not None:
                    config["method"] = method
                if h is not None:
                    config["heuristic"] = h
                cell_deps = deps
                if continues:  # the heuristic is the source run's; the student has no teacher
                    source_key = self.source_run(
                        pipe,
                        who,
                        source,
                        config.pop("heuristic", None),
                        seed,
                        deps,
                        figure,
                        merged_needs,
                    )
                    cell_deps = [source_key]
                key = _cell_key(stage, config, cell_deps)
                name = " ".join(
                    p
                    for p in (
                        "run" if stage == "advise" else stage,
                        who,
                        "-".join(x for x in (method, h) if x),
                        f"s{seed}",
                    )
                    if p
                )
                suffix = f"-{hashlib.sha256(tag.encode()).hexdigest()[:6]}" if tag else ""
                alias_parts = [self.scale, "run", who, method, h]
                alias = "-".join(p for p in alias_parts if p) + f"-s{seed}{suffix}"
                if tag and stage == "transfer":  # labels repeat across panels (modes)
                    shown = ", ".join(f"{k}={_show(v)}" for k, v in own.items() if k != "heuristic")
                    name += f" ({label}; {shown})" if shown else f" ({label})"
                elif tag:
                    name += f" ({label})"
                cell = Cell(
                    key=key,
                    name=name,
                    stage=stage,
                    config=config,
                    deps=tuple(cell_deps),
                    needs=merged_needs,
                    alias=alias if stage in STAGES else None,
                    unbuildable=unbuildable,
                )
                keys.append(self.add(cell, figure))
            cells[h or ""] = tuple(keys)
        return SeriesPlan(
            label=label,
            method=method,
            aggregate=s.get("aggregate"),
            cells=cells,
            needs=merged_needs,
        )

    def source_run(
        self,
        pipe: Pipeline,
        who: str,
        source: Mapping[str, Any],
        heuristic: str | None,
        seed: int,
        deps: Sequence[str],
        figure: str,
        needs: str | None,
    ) -> str:
        """The source EAA ``advise`` cell a ``continue`` transfer cell reads (same seed)."""
        if len(deps) < 2:
            raise ConfigError(
                f"{pipe.path}: students {who!r} continue an EAA run, which needs a teacher and a "
                'tree; add tree = "..." (a [trees] name)'
            )
        config = {**source, "method": "eaa", "seed": seed}
        if heuristic is not None:
            if config.get("heuristic", heuristic) != heuristic:
                raise ConfigError(
                    f"{pipe.path}: students {who!r} give the source run two heuristics "
                    f"({config['heuristic']!r} in source, {heuristic!r}); keep one"
                )
            config["heuristic"] = heuristic
        h = config.get("heuristic")
        key = _cell_key("advise", config, deps)
        parts = ("run", who, "source", f"eaa-{h}" if h else "eaa", f"s{seed}")
        cell = Cell(
            key=key,
            name=" ".join(p for p in parts if p),
            stage="advise",
            config=config,
            deps=tuple(deps),
            needs=needs,
            alias="-".join(p for p in (self.scale, "run", who, "source", "eaa", h) if p)
            + f"-s{seed}",
        )
        return self.add(cell, figure)


def _show(value: Any) -> str:
    return canonical_json(value) if isinstance(value, (bool, dict, list)) else str(value)


def _default_label(method: str | None, heuristic: str | None) -> str:
    parts = [(method or "").upper()]
    if heuristic:
        parts.append(heuristic[0].upper())
    return "-".join(p for p in parts if p)


def _fill(text: str, heuristic: str | None) -> str:
    if heuristic is None:
        return text
    return text.replace("{heuristic}", heuristic).replace("{H}", heuristic[0].upper())


def _expand(pipe: Pipeline, scale: str, expander: _Expander) -> FigurePlan:
    if scale not in pipe.scales:
        raise ConfigError(
            f"unknown scale {scale!r} for {pipe.path}; {pipe.path.parent / SCALES_FILE} declares "
            f"{', '.join(pipe.scales)}"
        )
    settings = at_scale(dict(pipe.figure), scale, pipe.scales)
    settings.setdefault("id", pipe.id)
    panels = []
    for raw_panel in pipe.panels:
        panel = dict(raw_panel)
        for h in panel.get("per_heuristic", [None]):
            title = _fill(str(panel.get("title", "")), h)
            series = tuple(
                expander.series(pipe, panel, s, h, pipe.id) for s in panel.get("series", [])
            )
            panels.append(PanelPlan(title=title, series=series, needs=panel.get("needs")))
    return FigurePlan(
        id=pipe.id, path=pipe.path, scale=scale, settings=settings, panels=tuple(panels)
    )


# --- manifests' config documents and ids ----------------------------------------------------------


@cache
def _env(env_id: str, overrides_json: str) -> Any:
    import json

    from eaa_cli.envs import make

    return make(env_id, **json.loads(overrides_json))


def _stage_doc(stage: str, config: Any, upstream: Sequence[Any], teacher: Any) -> dict[str, Any]:
    """The config document ``stage`` stores (and hashes) for ``config`` with these inputs.

    ``upstream`` holds the input cells' configs; ``teacher`` is the config of the teacher cell
    the inputs lead back to (a transfer's source env; None for a teacher). This mirrors each
    stage's ``store.build(config=...)``; a test checks that the ids agree with the stages' own.
    """
    if stage == "train-teacher":
        _env(config.env, canonical_json(config.env_overrides))  # refuses bad overrides now
        doc: dict[str, Any] = config.to_dict()
        return doc
    if teacher is None:
        raise ConfigError(f'a {stage} cell needs a teacher; add teacher = "..."')
    env = _env(teacher.env, canonical_json(teacher.env_overrides))
    if stage == "distill":
        recurrent = teacher.learner == "coma"
        return {
            **dataclasses.asdict(config),
            "env": teacher.env,
            "viper": dataclasses.asdict(config.viper_config(env, recurrent=recurrent)),
        }
    if stage == "advise":
        from eaa_cli.defaults import family_key
        from eaa_cli.stages.teachers import default_learner

        family = family_key(teacher.env, env)
        return {
            **config.to_dict(family, default_learner(teacher.env)),
            "env": teacher.env,
            "settings": dataclasses.asdict(config.settings(family)),
        }
    if stage == "train-ltt":
        from eaa_cli.stages.train_ltt import ltt_store_config

        return ltt_store_config(config, teacher.env, env)
    if stage == "transfer":
        from eaa_cli.advising.reflection import check_compatible
        from eaa_cli.stages.transfer import transfer_store_config

        has_tree = len(upstream) > 1
        if config.method == "continue":
            assert len(upstream) == 1, "a continue cell reads its source run only"
        elif config.uses_tree and not has_tree:
            raise ConfigError("method 'eaa' needs the teacher's tree; add tree = \"...\"")
        elif config.teacher_mode == "tree" and not has_tree:
            raise ConfigError("teacher_mode 'tree' needs a tree; add tree = \"...\"")
        target = _env(config.target_env, canonical_json(config.target_overrides))
        check_compatible(env, target, source=teacher.env, target=config.target_env)
        return transfer_store_config(
            config, teacher.env, teacher.env_overrides, source=env, target=target
        )
    raise AssertionError(f"no config document for stage {stage!r}")


def _unavailable(cell: Cell) -> str | None:
    """Why ``cell`` cannot be built with the code that exists (None if it can)."""
    from eaa_cli.advising.student import METHODS
    from eaa_cli.envs import ENVS

    if cell.stage not in STAGES:
        return STAGES.unknown_message(cell.stage)
    if cell.unbuildable is not None:
        return cell.unbuildable
    if cell.stage == "train-teacher":
        env_id = cell.config.get("env")
        if env_id not in ENVS:
            return ENVS.unknown_message(str(env_id))
        from eaa_cli.stages.teachers import DEFAULT_LEARNERS

        family = ENVS.get(str(env_id)).family
        if not cell.config.get("learner") and family not in DEFAULT_LEARNERS:
            return f"env {env_id!r} has no learner yet (family {family!r})"
    if cell.stage == "advise" and "method" in cell.config and cell.config["method"] not in METHODS:
        return METHODS.unknown_message(str(cell.config["method"]))
    if cell.stage == "transfer":
        from eaa_cli.stages.transfer import TRANSFER_METHODS

        method = str(cell.config.get("method", "eaa"))
        if method not in TRANSFER_METHODS:
            close = difflib.get_close_matches(method, TRANSFER_METHODS, n=1)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            return f"unknown transfer method {method!r}.{hint} Valid: {', '.join(TRANSFER_METHODS)}"
        if cell.config.get("target_env") not in ENVS:
            return ENVS.unknown_message(str(cell.config.get("target_env")))
    return None


def _student_unavailable(cell: Cell, teacher: Any) -> str | None:
    """Why an advised student of ``teacher``'s env cannot be trained yet (None if it can)."""
    from eaa_cli.stages.advise import ADVISED_LEARNERS
    from eaa_cli.stages.teachers import default_learner

    if cell.stage != "advise" or teacher is None:
        return None
    learner = default_learner(teacher.env)
    if learner in ADVISED_LEARNERS:
        return None
    return f"advising a {learner} student ({teacher.env}; #8)"


def plan(
    pipelines: Sequence[Pipeline | str | os.PathLike[str]],
    scale: str,
    store: ArtifactStore,
) -> Plan:
    """Expand ``pipelines`` at ``scale`` into cells and find out what each one needs.

    Each cell gets its predicted artefact id (config and input ids hashed as the store does) and a
    status: ``finished`` (in the store), ``todo``, ``missing`` (its env, method or stage does not
    exist yet and the pipeline says what it needs; so are the cells that read it), ``invalid`` (a
    value its stage refuses; the message is the stage's) or ``blocked`` (it reads an invalid cell).
    Cells are ordered teachers, trees, advised runs, transfer runs, each in declaration order.

    Raises
    ------
    ConfigError
        A pipeline file is malformed, or ``scale`` is not one of its scales.
    """
    loaded = [p if isinstance(p, Pipeline) else load_pipeline(p) for p in pipelines]
    expander = _Expander(scale)
    figures = [_expand(p, scale, expander) for p in loaded]
    # advise runs read trees and LtT teachers; transfer runs read advise runs
    rank = {"train-teacher": 0, "distill": 1, "train-ltt": 1, "advise": 2}
    order = sorted(expander.cells.values(), key=lambda c: rank.get(c.stage, 3))
    planned: dict[str, PlannedCell] = {}
    configs: dict[str, Any] = {}
    teacher_of: dict[str, Any] = {}  # cell key -> the config of the teacher its inputs lead to
    for cell in order:  # dependencies come first (teachers, trees, then runs)
        pc = PlannedCell(cell=cell, status="todo", figures=expander.figures_of[cell.key])
        planned[cell.key] = pc
        reason = _unavailable(cell)
        if reason is not None:
            if cell.needs:
                pc.status, pc.reason = "missing", f"needs {cell.needs}"
            else:
                pc.status, pc.reason = "invalid", f"{cell.name}: {reason}"
            continue
        deps = [planned[d] for d in cell.deps]
        bad = [d for d in deps if d.status in ("invalid", "blocked")]
        gone = [d for d in deps if d.status == "missing"]
        if bad:
            pc.status, pc.reason = "blocked", f"reads {bad[0].cell.name}, which is invalid"
            continue
        if gone:
            pc.status, pc.reason = "missing", gone[0].reason
            continue
        spec = STAGES.get(cell.stage)
        teacher = teacher_of.get(cell.deps[0]) if cell.deps else None
        not_advised = _student_unavailable(cell, teacher)
        if not_advised is not None:
            pc.status, pc.reason = "missing", f"needs {cell.needs or not_advised}"
            continue
        try:
            config = make_config(spec.config_cls(), cell.config, cell.stage)
            doc = _stage_doc(cell.stage, config, [configs[d] for d in cell.deps], teacher)
        except EaaError as exc:
            pc.status, pc.reason = "invalid", f"{cell.name}: {exc}"
            continue
        configs[cell.key] = config
        teacher_of[cell.key] = config if cell.stage == "train-teacher" else teacher
        pc.doc = _json_plain(doc)
        dep_ids: list[str] = []
        for d in cell.deps:  # valid dependencies, planned before this cell: each has its id
            dep_id = planned[d].id
            assert dep_id is not None, f"{cell.name}: dependency {d} has no id"
            dep_ids.append(dep_id)
        pc.id = artifact_id(cell.stage, pc.doc, dep_ids, __version__)
        pc.status = "finished" if store.exists(pc.id) else "todo"
    return Plan(scale=scale, cells=planned, figures=figures)


def _json_plain(obj: Any) -> Any:
    """``obj`` as plain JSON values, as the store hashes it."""
    import json

    return json.loads(canonical_json(obj))

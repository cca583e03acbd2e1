"""Fixtures shared by the test modules: the in-process ``eaa`` command line, and a tiny teacher.

``cli`` runs the command line through typer's ``CliRunner`` (no subprocess):
``cli("advise", "--teacher", "t", store=store)`` is ``eaa --store ROOT advise --teacher t``, and
the result carries ``exit_code``, ``output``, ``stdout`` and ``stderr``. ``tiny_teacher_store``
is a module's own store that already holds the session's one tiny teacher (``tiny-teacher``).
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner, Result

from eaa_cli.cli import app
from eaa_cli.store import ArtifactStore


@pytest.fixture(scope="session")
def cli() -> Callable[..., Result]:
    """Invoke ``eaa *args`` in this process; ``store`` (a root or an ArtifactStore) adds
    ``--store``, ``env`` sets environment variables for the call."""
    runner = CliRunner()

    def invoke(
        *args: str,
        store: Path | ArtifactStore | None = None,
        env: Mapping[str, str] | None = None,
    ) -> Result:
        root = store.root if isinstance(store, ArtifactStore) else store
        prefix = [] if root is None else ["--store", str(root)]
        return runner.invoke(app, [*prefix, *args], env=env)

    return invoke


@pytest.fixture(scope="session")
def tiny_teacher_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A store root holding one tiny USAR 4-room COMA teacher (600 episodes, greedy return 1.0),
    named ``tiny-teacher``; built once per session and never written to again (modules take
    their own copy, :func:`tiny_teacher_store`)."""
    from eaa_cli.stages.train_teacher import TrainTeacherConfig, train_teacher

    root = tmp_path_factory.mktemp("tiny-teacher")
    store = ArtifactStore(root)
    teacher = train_teacher(
        TrainTeacherConfig(episodes=600, eval_every=600, eval_episodes=5), store
    )
    store.set_name("tiny-teacher", teacher.id)
    return root


@pytest.fixture(scope="module")
def tiny_teacher_store(
    tiny_teacher_root: Path, tmp_path_factory: pytest.TempPathFactory
) -> ArtifactStore:
    """A module's own store, starting as a copy of :func:`tiny_teacher_root` (same ids, same
    bytes), so what one module builds never shows in another's."""
    root = tmp_path_factory.mktemp("store")
    shutil.copytree(tiny_teacher_root, root, dirs_exist_ok=True)
    return ArtifactStore(root)


class ActionRecorder:
    """An env whose ``step_arrays`` calls are recorded: ``actions`` holds each joint action.

    ``replayable`` (the env's, unless given) says whether batched evaluation may skip a game's
    steps that another game of the same seed plays; False records every game's own steps."""

    def __init__(self, env: Any, *, replayable: bool = False) -> None:
        self.replayable = replayable
        self.env = env
        self.actions: list[tuple[int, ...]] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)

    def step_arrays(self, actions: Any) -> Any:
        self.actions.append(tuple(int(a) for a in actions))
        return self.env.step_arrays(actions)


@pytest.fixture(scope="session")
def action_recorder() -> type[ActionRecorder]:
    """:class:`ActionRecorder`, to wrap an env with."""
    return ActionRecorder

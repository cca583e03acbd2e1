"""A teacher policy brought from outside eaa: a ``torch.export`` program that maps observations
to action logits.

Any torch policy can be a teacher once it is exported (``torch.export.export(module, (obs,))``
and ``torch.export.save(program, "policy.pt2")``): the program takes one float32 tensor of shape
``(n_agents, obs_dim)``, one observation row per agent in the env's agent order, and returns
``(n_agents, n_actions)`` logits (any scores whose argmax is the action; the state importance of
the heuristics is their spread). It is fed one step at a time through the :class:`StepPolicy`
methods, like the learners' own networks, so every stage that reads a teacher (``distill``,
``evaluate``, ``advise`` with ``--teacher-mode network``, ``train-ltt``) reads this one too. It has
no memory (``start_episode`` and ``record_actions`` do nothing): a recurrent policy must carry its
state in the observation. It does not learn, so it cannot initialise a student (``transfer
--method nn-transfer / nn-pretrain``).

``torch.export`` rather than TorchScript: ``torch.jit`` is deprecated, and an exported program
is a graph and weights, loaded without running the author's Python code.
"""

from __future__ import annotations

import hashlib
import logging
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from eaa_cli.errors import ConfigError, first_line

__all__ = ["LEARNER_NAME", "ExportedPolicy"]

_EXPORT = "torch.export.save(torch.export.export(policy, (obs,)), 'p.pt2')"

LEARNER_NAME = "exported"
"""the ``learner`` a ``teacher.json`` names for an imported ``torch.export`` policy"""


class ExportedPolicy:
    """A ``torch.export`` program as a step policy: ``(n_agents, obs_dim)`` → logits.

    Parameters
    ----------
    program : the loaded ``torch.export.ExportedProgram``
    n_agents, obs_dim, n_actions : the env's sizes (:meth:`check` tests the program against them)

    Raises
    ------
    ConfigError : (``check``) the program does not map an env observation to logits.
    """

    def __init__(self, program: Any, *, n_agents: int, obs_dim: int, n_actions: int) -> None:
        self.program = program
        self._module = program.module()
        self.n_agents = n_agents
        self.obs_dim = obs_dim
        self.n_actions = n_actions

    @classmethod
    def load(cls, path: Path, *, n_agents: int, obs_dim: int, n_actions: int) -> ExportedPolicy:
        """Read a program written by ``torch.export.save``.

        Raises
        ------
        ConfigError : the file is not a ``torch.export`` program.
        """
        fix = f"save the policy with {_EXPORT}"
        if not zipfile.is_zipfile(path):  # torch.export would log a traceback before raising
            raise ConfigError(f"{path} is not a torch.export program (not a zip archive); {fix}")
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
        if any("/code/__torch__/" in n for n in names):
            raise ConfigError(
                f"{path} is a TorchScript file (torch.jit is deprecated); export the module "
                f"instead: {_EXPORT}"
            )
        quiet = logging.getLogger("torch.export")
        level = quiet.level
        quiet.setLevel(logging.CRITICAL)
        try:
            program = torch.export.load(str(path))
        except Exception as exc:  # a damaged archive: user input, not a bug
            raise ConfigError(
                f"{path} is not a torch.export program ({first_line(exc)[:120]}); {fix}"
            ) from None
        finally:
            quiet.setLevel(level)
        return cls(program, n_agents=n_agents, obs_dim=obs_dim, n_actions=n_actions)

    def digest(self) -> str:
        """SHA-256 of the program's graph, signature, weights and constants.

        Stable where the file's bytes are not: ``torch.export.save`` names the archive's folder
        after the file, so one program saved as ``a.pt2`` and ``b.pt2`` differs byte for byte.
        """
        program = self.program
        h = hashlib.sha256()
        h.update(str(program.graph_module.code).encode())
        h.update(repr(program.graph_signature).encode())
        tensors = {**program.state_dict, **program.constants}
        for key in sorted(tensors):
            value = tensors[key]
            h.update(key.encode())
            if isinstance(value, torch.Tensor):
                t = value.detach().cpu().contiguous()
                h.update(f"{t.dtype}{tuple(t.shape)}".encode())
                h.update(t.numpy().tobytes() if t.numel() else b"")
            else:  # a script object constant: its repr is all there is to hash
                h.update(repr(value).encode())
        return h.hexdigest()

    def save(self, path: Path) -> None:
        """Write the program with ``torch.export.save`` (the same program and file name give the
        same bytes)."""
        torch.export.save(self.program, str(path))

    def start_episode(self) -> None:
        """Nothing to reset: the program has no memory."""

    def record_actions(self, actions: NDArray[np.int64]) -> None:
        """Nothing to record: the program does not read past actions."""

    def step_logits(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """Logits for this step, ``(n_agents, obs_dim) -> (n_agents, n_actions)`` float32."""
        with torch.no_grad():
            out = self._module(torch.as_tensor(np.asarray(obs, dtype=np.float32)))
        if isinstance(out, (tuple, list)):  # (logits, value, ...) policies: the first output
            out = out[0]
        logits: NDArray[np.float32] = out.detach().to(torch.float32).numpy()
        return logits

    def check(self, obs: NDArray[np.float32], *, source: str) -> None:
        """Raise a one-line ConfigError unless the program maps ``obs`` to finite logits of the
        env's shape (called once, on a reset observation, when a policy is imported)."""
        want = f"({self.n_agents}, {self.obs_dim}) float32 observations"
        try:
            logits = self.step_logits(obs)
        except Exception as exc:
            raise ConfigError(
                f"the policy {source} does not accept {want} ({first_line(exc)[:160]}); export it "
                "with an example input of that shape"
            ) from None
        shape = (self.n_agents, self.n_actions)
        if tuple(logits.shape) != shape:
            raise ConfigError(
                f"the policy {source} returns shape {tuple(logits.shape)} for {want}; it must "
                f"return {shape} logits (one row per agent, one column per action)"
            )
        if not np.all(np.isfinite(logits)):
            raise ConfigError(f"the policy {source} returns non-finite logits on a reset state")

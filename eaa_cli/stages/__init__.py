"""Stages: plain functions ``(config, input artefacts, store) -> Manifest``, one module per stage.

The CLI is a thin layer over these; a notebook can call them directly.
"""

from __future__ import annotations

__all__: list[str] = []

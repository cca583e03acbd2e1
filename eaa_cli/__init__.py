"""eaa: Explainable Action Advising (Guo et al., ICRA 2023) as a command-line toolkit and Python API."""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__"]

"""Decision trees: VIPER distillation of a teacher (:mod:`~eaa_cli.trees.viper`) and explanations as
root-to-leaf decision paths (:mod:`~eaa_cli.trees.paths`).

The student's internal model (``memory.py``) joins this package later.
"""

from __future__ import annotations

from eaa_cli.trees.paths import Condition, Explanation, TreeArrays, TreePolicy, render_text
from eaa_cli.trees.viper import OracleAnswer, TeacherOracle, ViperConfig, ViperResult, viper

__all__ = [
    "Condition",
    "Explanation",
    "TreeArrays",
    "TreePolicy",
    "render_text",
    "OracleAnswer",
    "TeacherOracle",
    "ViperConfig",
    "ViperResult",
    "viper",
]

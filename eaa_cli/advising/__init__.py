"""Action advising: heuristics (when), the teacher (what, with which explanation) and the advised
student's per-step logic (reuse, ask, act), paper Alg. 1 and DESIGN.md §5."""

from __future__ import annotations

from eaa_cli.advising.heuristics import HEURISTICS, HeuristicConfig, make_heuristic
from eaa_cli.advising.student import METHODS, Student, StudentConfig
from eaa_cli.advising.teacher import Teacher, TeacherAdvice

__all__ = [
    "HEURISTICS",
    "HeuristicConfig",
    "make_heuristic",
    "METHODS",
    "Student",
    "StudentConfig",
    "Teacher",
    "TeacherAdvice",
]

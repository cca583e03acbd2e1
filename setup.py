"""Build hook: compile the HFO simulator core with mypyc (optional; metadata: pyproject.toml).

``eaa_cli/envs/hfo_sim.py`` is copied to ``build/mypyc-src/eaa_cli/envs/_hfo_sim_native.py`` with
the sha256 of the source appended (``SOURCE_SHA256``), and mypyc compiles that copy into the
extension ``eaa_cli.envs._hfo_sim_native``; ``eaa_cli.envs.hfo_native`` uses it only while the
recorded hash matches the source. The extension is optional: with no C compiler, with mypyc
failing, or with ``EAA_NO_COMPILE=1``, the install goes on and the pure-Python source runs.
Floating-point contraction is switched off so that compiled arithmetic rounds as CPython's does.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

from setuptools import setup

SOURCE = Path("eaa_cli/envs/hfo_sim.py")
STAGING = Path("build/mypyc-src")
NATIVE = "_hfo_sim_native"


def native_extensions() -> list:
    """The mypyc extension of the simulator core, or [] when it cannot or should not be built."""
    if os.environ.get("EAA_NO_COMPILE", "") not in ("", "0"):
        return []
    try:
        from mypyc.build import mypycify
    except ImportError:
        print("eaa: mypyc not available; the HFO simulator runs as pure Python", file=sys.stderr)
        return []
    package = STAGING / "eaa_cli" / "envs"
    package.mkdir(parents=True, exist_ok=True)
    for init in (STAGING / "eaa_cli" / "__init__.py", package / "__init__.py"):
        init.write_text("")
    text = SOURCE.read_bytes()
    stamp = f'\nSOURCE_SHA256 = "{hashlib.sha256(text).hexdigest()}"\n'.encode()
    copy = package / f"{NATIVE}.py"
    copy.write_bytes(text + stamp)
    try:
        extensions = mypycify(["--ignore-missing-imports", str(copy)], opt_level="3")
    except (Exception, SystemExit) as exc:  # a type error mypyc rejects: build without it
        print(
            f"eaa: mypyc could not compile {SOURCE} ({exc}); it runs as pure Python",
            file=sys.stderr,
        )
        return []
    for ext in extensions:
        ext.optional = True  # a failing C compile skips the extension instead of the install
        if sys.platform != "win32":
            ext.extra_compile_args = [*ext.extra_compile_args, "-ffp-contract=off"]
    return extensions


setup(ext_modules=native_extensions())

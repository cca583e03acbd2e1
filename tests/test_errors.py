"""Shared validation helpers (sklearn-style messages) and the single-thread stage guard."""

from __future__ import annotations

import numpy as np
import pytest

from eaa_cli.errors import ConfigError, check_int, is_int


def test_is_int_accepts_numpy_ints_and_rejects_bools_and_floats() -> None:
    assert is_int(3) and is_int(np.int64(3))
    assert not is_int(True) and not is_int(3.0) and not is_int("3")


@pytest.mark.parametrize(
    ("value", "kwargs", "message"),
    [
        (0, {}, "'n' must be an int >= 1; got 0."),
        (2.5, {}, "'n' must be an int >= 1; got 2.5."),
        (-1, {"minimum": 0}, "'n' must be an int >= 0; got -1."),
        (0, {"optional": True}, "'n' must be an int >= 1 or None; got 0."),
        (None, {}, "'n' must be an int >= 1; got None."),
    ],
)
def test_check_int_messages(value, kwargs, message) -> None:
    with pytest.raises(ConfigError) as info:
        check_int("n", value, **kwargs)
    assert str(info.value) == message


def test_check_int_passes_valid_values() -> None:
    check_int("n", 1)
    check_int("n", 0, minimum=0)
    check_int("n", None, optional=True)


def test_single_threaded_pins_and_restores_threads() -> None:
    import torch
    from threadpoolctl import threadpool_info

    from eaa_cli.seeding import single_threaded

    before = torch.get_num_threads()

    @single_threaded()
    def inside() -> tuple[int, list[int]]:
        return torch.get_num_threads(), [p["num_threads"] for p in threadpool_info()]

    torch_threads, blas_threads = inside()
    assert torch_threads == 1 and all(n == 1 for n in blas_threads)
    assert inside() == (1, blas_threads)  # re-entrant: a fresh context per call
    assert torch.get_num_threads() == before

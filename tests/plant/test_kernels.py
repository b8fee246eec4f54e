"""The compiled kernels' boundary: the layouts they share with Python, and arguments they refuse.

A kernel indexes raw memory, so a wrong array must be refused before it is read: ValueError
naming the argument, never a crash or a silent read past an array's end.
"""
import numpy as np
import pytest

from platform_sim import _kernels, contract
from servo_controller.laws import pdf
from servo_controller.laws.excitation import INJECTION_POINTS


def test_the_kernels_index_the_state_joints_as_the_contract_does():
    assert _kernels.STATE_JOINTS == {name: contract.STATE_JOINTS.index(name)
                                     for name in _kernels.STATE_JOINTS}


def test_every_injection_point_has_its_own_kernel_code():
    assert sorted(pdf.INJECTION_CODES) == sorted(INJECTION_POINTS)
    assert len(set(pdf.INJECTION_CODES.values()) | {pdf.NO_INJECTION}) == len(INJECTION_POINTS) + 1


def test_a_map_is_applied_row_by_row_in_column_order():
    rng = np.random.default_rng(7)
    matrix, w = rng.normal(size=(37, 25)) * 10.0 ** rng.integers(-8, 8, (37, 25)), rng.normal(
        size=25)
    out = np.empty(37)
    _kernels.apply_map(matrix, w, out)
    in_order = [float(sum((a * b for a, b in zip(row.tolist(), w.tolist(), strict=True)), 0.0))
                for row in matrix]
    assert out.tolist() == in_order


def test_wrong_arrays_are_refused_by_name():
    matrix, w, out = np.ones((3, 4)), np.ones(4), np.empty(3)
    with pytest.raises(ValueError, match="matrix, w and out do not fit"):
        _kernels.apply_map(matrix, w, np.empty(2))
    with pytest.raises(ValueError, match="w: need a 1-D float64 array"):
        _kernels.apply_map(matrix, w.astype(np.float32), out)
    with pytest.raises(ValueError, match="matrix: need a C-contiguous"):
        _kernels.apply_map(np.ones((4, 3)).T, w, out)
    read_only = np.empty(3)
    read_only.flags.writeable = False
    with pytest.raises(ValueError, match="out: need a C-contiguous writable"):
        _kernels.apply_map(matrix, w, read_only)
    with pytest.raises(ValueError, match="w: need a 1-D float64 array, got format >d"):
        _kernels.apply_map(matrix, w.astype(">f8"), out)
    with pytest.raises(TypeError, match="takes 3 arguments"):
        _kernels.apply_map(matrix, w)
    maps, work, no_signs = np.ones((1, 3, 4)), np.ones(4), np.zeros(0, dtype=bool)

    def machine_period(maps, new_command, first, n, series_width):
        _kernels.common_machine_period(
            0.0, 0.0, 1.0, np.zeros((2, 2)), False, maps, new_command, work, first, n, False,
            no_signs, no_signs, series_width, np.empty(series_width - n),
            np.zeros((16, max(n, 1))), 1.0, 1e-9, np.empty(16))
    for first, n, series_width in ((-7, 1, 1), (0, -1, 1)):  # would reach before an array
        with pytest.raises(ValueError, match="the period's maps, work vector"):
            machine_period(maps, np.ones(1, dtype=bool), first, n, series_width)
    with pytest.raises(ValueError, match="the period's maps, work vector"):  # no piece
        machine_period(np.ones((0, 3, 4)), np.ones(0, dtype=bool), 2, 1, 2)
    filters = (np.ones(1), np.ones(1), np.zeros((0, 2)), np.zeros(2)) * 2
    measured = np.zeros(len(contract.STATE_JOINTS))
    with pytest.raises(ValueError, match="the PDF's state, constants or filters do not fit"):
        _kernels.pdf_step(np.zeros(3), np.zeros(pdf.PDF_CONSTANTS["size"]), *filters, measured,
                          measured, np.zeros(6), np.zeros(2), np.empty(2))
    with pytest.raises(ValueError, match="reference must be"):
        _kernels.pdf_step(np.zeros(pdf.STATE_SIZE), np.zeros(pdf.PDF_CONSTANTS["size"]),
                          *filters, measured, measured, np.zeros(5), np.zeros(2), np.empty(2))

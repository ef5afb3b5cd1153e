"""The output-buffer layouts: one declaration (the result classes' Out fields) for offsets,
views and the kernels' indices."""

import numpy as np
import pytest

from vdc_core.arm import ArmResult, arm_output_layout
from vdc_core.arm import O as ARM_INDEX
from vdc_core.buffers import BufferLayout, Out, field_index, out_fields
from vdc_core.platform import PLATFORM_LAYOUT, PlatformResult
from vdc_core.platform import O as PLATFORM_INDEX


def test_layout_offsets_sizes_and_views():
    lay = BufferLayout.of([("a", (2,)), ("b", (3, 2)), ("c", (0,)), ("d", (1,))])
    np.testing.assert_array_equal(lay.offsets, [0, 2, 8, 8, 9])
    assert lay.size == 9 and lay.slice("b") == slice(2, 8)
    buf = np.arange(9.0)
    v = lay.views(buf)
    assert v["b"].shape == (3, 2) and v["c"].shape == (0,)
    np.testing.assert_array_equal(v["b"].ravel(), buf[2:8])
    v["d"][0] = -1.0  # views, not copies
    assert buf[8] == -1.0
    np.testing.assert_array_equal(lay.view(buf, "a"), [0.0, 1.0])


def test_layout_errors_name_the_fields():
    with pytest.raises(ValueError, match="duplicate"):
        BufferLayout.of([("a", (1,)), ("a", (2,))])
    with pytest.raises(KeyError, match="fields: a, b"):
        BufferLayout.of([("a", (1,)), ("b", (2,))]).slice("zz")


@pytest.mark.parametrize("n", [1, 2, 7, 12])
def test_arm_result_fields_are_the_kernel_layout(n):
    """Every Out field of ArmResult is a view of its own span of the buffer, in the declared order."""
    lay = arm_output_layout(n, n_theta=13 * n + 13, filter_order=5)
    names = [f.name for f in out_fields(ArmResult)]
    assert list(lay.names) == names == list(ARM_INDEX._fields)
    assert [getattr(ARM_INDEX, k) for k in names] == list(range(len(names)))
    buf = np.arange(float(lay.size))
    res = ArmResult(buf, lay, np.zeros((n + 1, 6, 6)), np.zeros(3))
    for k, name in enumerate(names):
        v = getattr(res, name)
        assert v.shape == lay.shapes[k]
        assert v.size == 0 or np.shares_memory(v, buf)
        np.testing.assert_array_equal(v.ravel(), buf[lay.offsets[k]:lay.offsets[k + 1]])
    assert res.V.shape == (n + 1, 6) and res.x_f.shape == (5, 2 * n + 6) and res.vpf_T.shape == (n - 1,)
    assert set(res.vpf) == {"Pp", "B", "T", "TEE"}


def test_platform_result_fields_are_the_kernel_layout():
    names = [f.name for f in out_fields(PlatformResult)]
    assert list(PLATFORM_LAYOUT.names) == names == list(PLATFORM_INDEX._fields)
    assert PLATFORM_LAYOUT.shapes[names.index("theta")] == (70,)


def test_field_index_of_a_record():
    class R:
        x = Out(2)
        y = Out("n", 3)

    assert field_index(R) == (0, 1) and field_index(R).y == 1
    assert BufferLayout.of_record(R, n=4).shapes == ((2,), (4, 3))
    assert isinstance(R.x, Out)  # class access gives the descriptor

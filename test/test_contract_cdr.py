"""contract.multiarray_to_cdr: the bytes rclpy's serializer gives for the same message (the same length, and
rclpy's own deserializer reads back the same message; rclpy leaves its alignment padding uninitialised, so
the padding bytes are not compared), and read back by the twin's own CDR reader (block_from_cdr)."""

from __future__ import annotations

import numpy as np
import pytest

from valvetrain_twin.contract import CHANNELS, block_from_cdr, channel_label, multiarray_to_cdr

pytest.importorskip("rclpy")


def _same_message(ours: bytes, theirs: bytes) -> None:
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray

    assert len(ours) == len(theirs)
    assert ours[:4] == theirs[:4] == b"\x00\x01\x00\x00"
    a, b = deserialize_message(ours, Float64MultiArray), deserialize_message(theirs, Float64MultiArray)
    assert [(d.label, d.size, d.stride) for d in a.layout.dim] == [(d.label, d.size, d.stride) for d in b.layout.dim]
    assert a.layout.data_offset == b.layout.data_offset == 0
    assert bytes(memoryview(a.data)) == bytes(memoryview(b.data))
    n = 8 * len(b.data)
    assert ours[len(ours) - n:] == theirs[len(theirs) - n:]       # the data, at the same place


@pytest.mark.parametrize("n", [0, 1, 7, 630, 2520])
def test_block_bytes_equal_rclpys(n, ros_env):  # noqa: ARG001 - rclpy in the process: the isolated domain
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Float64MultiArray

    from valvetrain_twin.ros.common import pack_block

    rng = np.random.default_rng(n)
    a = rng.normal(size=(n, len(CHANNELS)))
    ours = multiarray_to_cdr(a, ("sample", channel_label(CHANNELS)))
    _same_message(ours, serialize_message(pack_block(a, CHANNELS)))
    back, ch = block_from_cdr(ours)
    np.testing.assert_array_equal(back, a.reshape(n, len(CHANNELS)))
    assert ch == list(CHANNELS) or [tuple(c) for c in ch] == [tuple(c) for c in CHANNELS]
    m = deserialize_message(ours, Float64MultiArray)
    assert [d.size for d in m.layout.dim] == [n, len(CHANNELS)]
    assert [d.stride for d in m.layout.dim] == [n * len(CHANNELS), len(CHANNELS)]


@pytest.mark.parametrize("label", ["", "a", "ab", "abc", "abcd", "ä-lobe"])
def test_label_padding_and_three_axes(label, ros_env):  # noqa: ARG001
    """Every label length modulo 4 (the alignment after each string), and the camshaft's 3-axis layout."""
    from rclpy.serialization import serialize_message

    from valvetrain_twin.ros.common import pack_camshaft_block

    lobes = [label or "x", "c2_exhaust"]
    chans = CHANNELS[:3]
    a = np.arange(2 * 5 * 3, dtype=float).reshape(2, 5, 3)
    ours = multiarray_to_cdr(a, (",".join(lobes), "sample", channel_label(chans)))
    _same_message(ours, serialize_message(pack_camshaft_block(a, lobes, chans)))

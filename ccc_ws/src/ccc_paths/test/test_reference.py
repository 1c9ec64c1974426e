# SPDX-License-Identifier: Apache-2.0
"""The wire form of the reference and the controller-side buffer (ROS-free)."""

import numpy as np

from ccc_paths.presets import build_preset, PresetParams
from ccc_paths.reference import (
    decode_curvature,
    decode_heading,
    encode_heading,
    encode_heading_rate,
    NS_PER_S,
    Reference,
    reference_from_path,
    ReferenceBuffer,
    sample_count,
    sample_times_ns,
)

RATE = 1000.0


def test_sample_times_are_integer_nanoseconds_on_the_grid():
    t = sample_times_ns(5, 3000.0, 4)
    assert t.tolist() == [5, 5 + 333_333, 5 + 666_667, 5 + 1_000_000]


def test_sample_count_covers_the_duration_with_the_last_sample_at_or_before_the_end():
    assert sample_count(9.0, RATE) == 9001  # both ends on the grid
    assert (
        sample_count(1.001, RATE) == 1002
    )  # 1.001 * 1000 = 1000.9999999999999: still on the grid
    assert sample_count(0.0015, RATE) == 2  # 0, 1 ms; 2 ms is past the end
    assert sample_count(0.0, RATE) == 1


def test_heading_and_curvature_survive_the_encoding():
    angles = np.linspace(-np.pi + 1e-3, np.pi - 1e-3, 101)
    tangent = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    np.testing.assert_allclose(decode_heading(encode_heading(tangent)), tangent, atol=1e-15)
    velocity = tangent * 2.5e-6
    curvature = np.full(101, 1 / 400e-9)
    np.testing.assert_allclose(
        decode_curvature(encode_heading_rate(curvature, velocity), velocity), curvature, rtol=1e-15
    )
    assert decode_curvature(np.array([0.0]), np.zeros((1, 2)))[0] == 0.0  # at rest: no curvature


def test_reference_from_path_matches_the_path_to_rounding():
    path = build_preset("line_circle", PresetParams())
    n = int(path.duration * RATE) + 1
    ref = reference_from_path(path, sample_times_ns(0, RATE, n))
    sample = path.sample(np.arange(n) / RATE)
    np.testing.assert_allclose(ref.position, sample.position, atol=1e-18)
    np.testing.assert_allclose(ref.tangent, sample.tangent, atol=1e-14)
    moving = np.hypot(*sample.velocity.T) > 0
    np.testing.assert_allclose(ref.curvature[moving], sample.curvature[moving], rtol=1e-12)


def chunked_buffer(ref: Reference, size: int, skip: int | None = None) -> ReferenceBuffer:
    buffer = ReferenceBuffer()
    for i, start in enumerate(range(0, len(ref), size)):
        if i != skip:
            rows = slice(start, start + size)
            buffer.insert(
                0,
                Reference(
                    *(
                        getattr(ref, f)[rows]
                        for f in (
                            "t_ns",
                            "position",
                            "velocity",
                            "acceleration",
                            "tangent",
                            "curvature",
                        )
                    )
                ),
            )
    return buffer


def test_buffer_lookup_exact_interpolated_held_and_missing():
    path = build_preset("tangent_circle", PresetParams())
    n = int(path.duration * RATE) + 1
    ref = reference_from_path(path, sample_times_ns(0, RATE, n))
    buffer = chunked_buffer(ref, 1000)
    exact = buffer.lookup(int(ref.t_ns[4321]))
    np.testing.assert_array_equal(exact.position, ref.position[4321:4322])
    mid = buffer.lookup(int(ref.t_ns[4321]) + 500_000)
    np.testing.assert_allclose(mid.position[0], ref.position[4321:4323].mean(axis=0), atol=1e-18)
    before = buffer.lookup(-NS_PER_S)
    np.testing.assert_array_equal(before.position, ref.position[:1])
    assert not before.velocity.any()
    end = int(ref.t_ns[-1])
    assert buffer.lookup(end + 10 * 1_000_000) is None  # the end is not announced yet: wait
    buffer.set_end(0, end)
    held = buffer.lookup(end + 10 * 1_000_000)
    np.testing.assert_array_equal(held.position, ref.position[-1:])
    assert not held.velocity.any()
    gap = chunked_buffer(ref, 1000, skip=3)
    assert gap.lookup(int(ref.t_ns[3500])) is None  # that chunk has not arrived: wait


def test_point_reads_the_rows_walking_the_grid_forward_and_back_and_holds_at_rest():
    path = build_preset("tangent_circle", PresetParams())
    n = int(path.duration * RATE) + 1
    still = reference_from_path(path, sample_times_ns(0, RATE, n))
    # moving at both ends, so that what is held there differs from the rows
    ref = Reference(
        still.t_ns, still.position, still.velocity + 1e-4, still.acceleration + 1.0,
        still.tangent, still.curvature + 1e3,
    )
    buffer = chunked_buffer(ref, 1000)
    buffer.set_end(0, int(ref.t_ns[-1]))
    rows = np.concatenate(
        [ref.position, ref.velocity, ref.acceleration, ref.tangent, ref.curvature[:, None]], axis=1
    )
    # forward sample by sample (the hint), then backwards in strides (a search each time)
    for i in list(range(1, 60)) + list(range(n - 1, 0, -97)):
        point = buffer.point(int(ref.t_ns[i]))
        assert all(type(value) is float for value in point)
        assert np.array(point).tobytes() == rows[i].tobytes()
        assert buffer.lookup(int(ref.t_ns[i])).position.tobytes() == ref.position[i].tobytes()
    for t_ns, i in ((-NS_PER_S, 0), (0, 0), (int(ref.t_ns[-1]) + 1, n - 1)):
        held = buffer.point(t_ns)
        assert (held.x, held.y, held.tx, held.ty) == (
            *ref.position[i].tolist(), *ref.tangent[i].tolist()
        )
        assert (held.vx, held.vy, held.ax, held.ay, held.curvature) == (0.0,) * 5
    gap = chunked_buffer(ref, 1000, skip=3)
    assert gap.point(int(ref.t_ns[3500])) is None


def test_a_new_trajectory_replaces_the_old_one():
    path = build_preset("line_circle", PresetParams())
    ref = reference_from_path(path, sample_times_ns(0, RATE, 100))
    buffer = chunked_buffer(ref, 50)
    later = Reference(
        ref.t_ns + 10 * NS_PER_S,
        ref.position + 1e-6,
        ref.velocity,
        ref.acceleration,
        ref.tangent,
        ref.curvature,
    )
    buffer.insert(10 * NS_PER_S, later)
    assert buffer.t0_ns == 10 * NS_PER_S and len(buffer.samples) == 100
    np.testing.assert_array_equal(buffer.lookup(10 * NS_PER_S).position, later.position[:1])


def test_interpolation_between_samples_equals_the_array_formula_bit_for_bit():
    path = build_preset("line_circle", PresetParams())
    n = int(path.duration * RATE) + 1
    ref = reference_from_path(path, sample_times_ns(0, RATE, n))
    buffer = chunked_buffer(ref, 1000)
    rng = np.random.default_rng(5)
    fields = ("position", "velocity", "acceleration", "curvature")
    for i in rng.integers(1, n - 1, 300):
        offset = int(rng.integers(1, 1_000_000))
        got = buffer.lookup(int(ref.t_ns[i]) + offset)
        w = offset / 1_000_000
        for name in fields:
            rows = getattr(ref, name)[i:i + 2]
            np.testing.assert_array_equal(getattr(got, name)[0], (1.0 - w) * rows[0] + w * rows[1])
        tangent = (1.0 - w) * ref.tangent[i] + w * ref.tangent[i + 1]
        np.testing.assert_array_equal(got.tangent[0], tangent / np.linalg.norm(tangent))
        assert got.t_ns.tolist() == [int(ref.t_ns[i]) + offset]
        assert got.position.shape == (1, 2) and got.curvature.shape == (1,)

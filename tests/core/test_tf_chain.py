"""Dynamic transforms: interpolation, and chains through static and dynamic edges."""

from __future__ import annotations

import numpy as np
import pytest

from lislam_cli.core import so3
from lislam_cli.core.frames import FrameTree, StaticTransform, Transform
from lislam_cli.core.tf_chain import DynamicEdges, DynamicTransform, chain_at, find_chain
from lislam_cli.errors import LogError


def _random_transform(rng: np.random.Generator) -> Transform:
    return Transform(so3.exp(rng.normal(size=3)), rng.normal(size=3))


def _joint(rng: np.random.Generator, stamps: list[int]) -> tuple[DynamicTransform, list[Transform]]:
    edges = DynamicEdges()
    samples = [_random_transform(rng) for _ in stamps]
    for s, t in zip(stamps, samples, strict=True):
        edges.add("base", "pan", s, t)
    return edges.build()["pan"], samples


def test_interpolation_is_linear_and_geodesic() -> None:
    rng = np.random.default_rng(1)
    joint, samples = _joint(rng, [100, 200, 400])
    for k, s in enumerate([100, 200, 400]):  # at a sample: that sample
        at = joint.at(s)
        assert at is not None
        assert np.array_equal(at.rotation, samples[k].rotation)
        assert np.array_equal(at.translation, samples[k].translation)
    at = joint.at(250)  # a quarter of the way from 200 to 400
    assert at is not None
    a, b = samples[1], samples[2]
    np.testing.assert_allclose(
        at.translation, a.translation + 0.25 * (b.translation - a.translation)
    )
    step = so3.log(a.rotation.T @ b.rotation)
    np.testing.assert_allclose(so3.log(a.rotation.T @ at.rotation), 0.25 * step, atol=1e-12)
    np.testing.assert_allclose(at.rotation.T @ at.rotation, np.eye(3), atol=1e-12)
    assert joint.at(99) is None  # no extrapolation
    assert joint.at(401) is None
    assert joint.span == (100, 400)


def test_edges_sorted_duplicates_and_conflicts() -> None:
    edges = DynamicEdges()
    t = [Transform.of(np.eye(3), [float(k), 0.0, 0.0]) for k in range(4)]
    edges.add("base", "pan", 300, t[0])
    edges.add("base", "pan", 100, t[1])
    edges.add("base", "pan", 100, t[2])  # a repeated stamp: the first kept
    edges.add("other", "pan", 200, t[3])  # a second parent: a conflict
    joint = edges.build()["pan"]
    assert joint.stamps.tolist() == [100, 300]
    assert joint.translations[:, 0].tolist() == [1.0, 0.0]
    assert edges.conflicts == {"pan": {"base", "other"}}
    with pytest.raises(LogError, match="'pan' has several parents on /tf"):
        find_chain(FrameTree(), {"pan": joint}, "base", "pan", edges.conflicts)


def test_chain_through_static_and_dynamic_edges() -> None:
    """imu <-static- base -dynamic-> pan -static-> camera: T_IC(t) composed by hand."""
    rng = np.random.default_rng(2)
    joint, _ = _joint(rng, [0, 1000])
    T_BI, T_PC = _random_transform(rng), _random_transform(rng)
    tree = FrameTree([StaticTransform("base", "imu", T_BI), StaticTransform("pan", "camera", T_PC)])
    hops = find_chain(tree, {"pan": joint}, "imu", "camera")
    assert hops is not None
    assert [(h.dynamic, h.inverse) for h in hops] == [(False, False), (True, False), (False, True)]
    for stamp in (0, 300, 1000):
        got = chain_at(hops, stamp)
        assert isinstance(got, Transform)
        T_BP = joint.at(stamp)
        assert T_BP is not None
        expected = T_BI.inverse().compose(T_BP).compose(T_PC)
        np.testing.assert_allclose(got.rotation, expected.rotation, atol=1e-12)
        np.testing.assert_allclose(got.translation, expected.translation, atol=1e-12)
    assert chain_at(hops, 1001) is joint  # outside the joint's samples: the edge says so
    assert find_chain(tree, {}, "imu", "camera") is None


def test_a_static_transform_of_a_child_wins() -> None:
    rng = np.random.default_rng(3)
    joint, _ = _joint(rng, [0, 10])
    fixed = _random_transform(rng)
    tree = FrameTree([StaticTransform("base", "pan", fixed)])
    hops = find_chain(tree, {"pan": joint}, "base", "pan")
    assert hops is not None
    assert not any(h.dynamic for h in hops)
    got = chain_at(hops, 10**6)  # static: any stamp
    assert isinstance(got, Transform)
    np.testing.assert_allclose(got.translation, fixed.translation)

"""Dual-Domain Mask Fusion (eq 7): both branches, the threshold tau, and pairing."""

from __future__ import annotations

import numpy as np
from cormorant.perception.ddmf import fuse, fuse_pair, fused_mask
from cormorant.perception.masks.base import InstanceMask


def box(y0: int, y1: int, x0: int, x1: int, shape=(40, 60)) -> np.ndarray:
    m = np.zeros(shape, bool)
    m[y0:y1, x0:x1] = True
    return m


def test_eq7_overlap_gives_the_intersection() -> None:
    a, b = box(5, 20, 5, 30), box(10, 30, 20, 50)
    f = fuse_pair(a, b)
    assert np.array_equal(f, a & b)
    assert f.sum() == 10 * 10


def test_eq7_disjoint_gives_the_union() -> None:
    a, b = box(0, 10, 0, 10), box(20, 30, 30, 40)
    f = fuse_pair(a, b)
    assert np.array_equal(f, a | b)
    assert f.sum() == 200


def test_tau_drops_weak_masks_and_pairs_by_overlap() -> None:
    skid_2d = InstanceMask(box(5, 15, 5, 55), 0.9, "2d")
    skid_3d = InstanceMask(box(7, 17, 3, 50), 0.8, "3d")  # overlaps: intersection
    only_3d = InstanceMask(box(25, 35, 5, 55), 0.7, "3d")  # no 2D partner: kept whole (union)
    weak_2d = InstanceMask(box(25, 35, 5, 55), 0.2, "2d")  # below tau: ignored
    out = fuse([skid_2d, weak_2d], [skid_3d, only_3d], tau=0.5)
    assert [f.branch for f in out] == ["intersection", "union"]
    assert np.array_equal(out[0].mask, skid_2d.mask & skid_3d.mask)
    assert np.array_equal(out[1].mask, only_3d.mask)
    m = fused_mask(out, (40, 60))
    assert m.sum() == out[0].area + out[1].area
    # with a tau below the weak mask's confidence it pairs with only_3d: intersection
    out = fuse([skid_2d, weak_2d], [skid_3d, only_3d], tau=0.1)
    assert [f.branch for f in out] == ["intersection", "intersection"]


def test_one_2d_blob_over_two_3d_instances_yields_two() -> None:
    blob = InstanceMask(box(0, 40, 0, 60), 0.9, "2d")
    a, b = InstanceMask(box(2, 8, 0, 60), 0.9, "3d"), InstanceMask(box(30, 36, 0, 60), 0.9, "3d")
    out = fuse([blob], [a, b], 0.5)
    assert len(out) == 2 and all(f.branch == "intersection" for f in out)
    assert np.array_equal(out[0].mask, a.mask) and np.array_equal(out[1].mask, b.mask)


def test_2d_only_instance_is_kept_by_the_union_branch() -> None:
    a = InstanceMask(box(0, 5, 0, 5), 0.9, "2d")
    b = InstanceMask(box(20, 25, 20, 25), 0.9, "3d")
    out = fuse([a], [b], 0.5)
    assert sorted(f.branch for f in out) == ["union", "union"]
    assert fused_mask(out, (40, 60)).sum() == 50
    assert fuse([], [], 0.5) == []


def test_a_speck_touching_a_mask_is_not_its_pair() -> None:
    skid_3d = InstanceMask(box(5, 15, 0, 60), 0.9, "3d")  # 600 px
    speck = InstanceMask(box(4, 8, 10, 14), 0.9, "2d")  # 16 px, 12 inside: IoU 0.02
    out = fuse([speck], [skid_3d], 0.5)
    assert sorted(f.branch for f in out) == ["union", "union"]
    assert fused_mask(out, (40, 60)).sum() == 600 + 4
    # the same overlap with a 10x looser pairing threshold is a pair: intersection
    out = fuse([speck], [skid_3d], 0.5, pair_iou=0.01)
    assert [f.branch for f in out] == ["intersection"] and out[0].area == 12

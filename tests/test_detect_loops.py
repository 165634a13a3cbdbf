"""Looped arms (core.detect.loops; thesis Sec. 3.2.7, Fig. 3.6, regions R3 / R4) on synthetic masks.

The figures are drawn on a 2 cm grid (50 px/m, the detector's default ``grid_m``) with the
default body's proportions (1.75 m: upper arm radius 4.7 cm, a 5 px wide arm): hands touching over
the head, a hand on the hip (akimbo), legs touching at the knees (a hole that is no arm), a hole
in the chest from the sensor (ringed by the trunk: no strip), and no hole at all. The detector on
the simulated scenarios is in tests/test_detect_scenarios.py (``test_looped_arms_over_seeds``).
"""
from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from depth_mocap.core.detect.body import BodyCalibration
from depth_mocap.core.detect.limbs import LimbFit, TrunkModel
from depth_mocap.core.detect.loops import LoopArms, arm_regions, find_loops, template_mask, wrist_at_contact

S = 50.0  # grid px per metre
BODY = BodyCalibration.from_height(1.75)
H, W = 140, 90
SHOULDERS = (np.array([36.0, 33.0]), np.array([54.0, 33.0]))
CROTCH = np.array([45.0, 80.0])
#: an upright template: axis up (-v), side = image right, shoulder line at v = 30
TEMPLATE = SimpleNamespace(axis=np.array([0.0, -1.0]), side=np.array([1.0, 0.0]), shoulder_mid=np.array([45.0, 30.0]),
                           waist_axis=np.array([0.0, -1.0]), waist=np.array([45.0, 75.0]))


def _line(img, pts, width=4):
    cv2.polylines(img, [np.array(pts, np.int32).reshape(-1, 1, 2)], False, 1, thickness=width)


def _body(arms="down", legs="apart", chest_hole=0):
    """(mask, arm pixels) of a synthetic person facing the camera (crop px, v down)."""
    img = np.zeros((H, W), np.uint8)
    cv2.circle(img, (45, 21), 4, 1, -1)                      # head (r 8 cm)
    cv2.rectangle(img, (42, 24), (48, 31), 1, -1)            # neck
    cv2.rectangle(img, (36, 30), (54, 77), 1, -1)            # trunk (38 cm)
    arm = np.zeros_like(img)
    if arms == "over_head":   # both arms up, elbows out, hands touching over the head
        _line(arm, [(36, 33), (26, 17), (43, 7)])
        _line(arm, [(54, 33), (64, 17), (47, 7)])
    elif arms == "akimbo":   # the subject's right hand on the hip (image left), the left arm hanging
        _line(arm, [(35, 33), (22, 47), (35, 62)])
        _line(arm, [(56, 33), (58, 50), (59, 68)])
    else:
        _line(arm, [(34, 33), (31, 50), (30, 68)])
        _line(arm, [(56, 33), (58, 50), (59, 68)])
    img |= arm
    if legs == "apart":
        cv2.rectangle(img, (37, 77), (43, 135), 1, -1)
        cv2.rectangle(img, (47, 77), (53, 135), 1, -1)
    else:  # thighs apart, knees touching, shins apart: a hole between the thighs
        _line(img, [(39, 77), (43, 104), (39, 135)], width=6)
        _line(img, [(51, 77), (47, 104), (51, 135)], width=6)
    if chest_hole:  # missing depth on the chest, chest_hole px wide (and 8 px, 16 cm, tall)
        img[45:53, 45 - chest_hole // 2:45 - chest_hole // 2 + chest_hole] = 0
    return img.astype(bool), arm.astype(bool)


#: the torso and waist templates' pixels
TRUNK = np.zeros((H, W), bool)
TRUNK[30:78, 36:55] = True


def _regions(mask, z=None, model=None):
    loops = find_loops(mask, S, BODY.upper_arm_r_m)
    return loops, arm_regions(loops, TEMPLATE, SHOULDERS, CROTCH, S, BODY.upper_arm_m, BODY.shoulder_width_m,
                              mask.shape, TRUNK, z, model)


def test_no_hole_no_loop():
    mask, _ = _body()
    assert find_loops(mask, S, BODY.upper_arm_r_m) == ()
    assert template_mask(mask, ()) is mask


def test_hands_touching_over_the_head_are_two_looped_arms():
    mask, arm = _body("over_head")
    loops, arms = _regions(mask)
    assert len(loops) == 1 and loops[0].upper
    assert set(arms.regions) == {-1, 1} and set(arms.kinds.values()) == {"two_arms"}
    left, right = arms.regions[-1], arms.regions[1]   # image left / right of the trunk axis
    assert not (left & right).any()
    # each region is the arm on its side: most of its drawn pixels above the shoulders, no head
    # pixel, nothing of the trunk
    vv, uu = np.mgrid[0:H, 0:W]
    for reg, side in ((left, uu < 45), (right, uu > 45)):
        mine = arm & side & (vv < 28)
        assert np.count_nonzero(reg & mine) >= 0.7 * np.count_nonzero(mine)
        assert np.count_nonzero(reg & ~arm) <= 0.1 * np.count_nonzero(reg)
    head = np.zeros((H, W), np.uint8)
    cv2.circle(head, (45, 21), 4, 1, -1)
    assert not ((left | right) & head.astype(bool) & ~arm).any()
    # the loop closes where the hands meet: over the head, on the midline
    cv_, cu = np.nonzero(arms.contact)
    assert cv_.size and np.all(np.abs(cu - 45) <= 3) and cv_.max() < 14
    # the template does not see the arms above the head (its head buffer would count them)
    tm = template_mask(mask, loops)
    assert not (tm & arm & (vv < 26)).any()
    assert (tm | ~(mask & head.astype(bool) & ~arm)).all()  # the head is kept
    assert np.count_nonzero(mask & ~arm & ~tm) <= 0.05 * np.count_nonzero(arm)


def _depth(mask, arm, arm_front_m):
    """(z, trunk model) of the synthetic person: the trunk's front plane at 2 m, the body at it,
    the arm pixels ``arm_front_m`` in front of it (negative: behind)."""
    z = np.where(mask, 2.0, 0.0).astype(np.float32)
    z[arm] = 2.0 - arm_front_m
    return z, TrunkModel(np.array([2.0, 0.0, 0.0, 0.0]), np.array([45.0, 30.0]), np.array([1.0, 0.0]), 0.005, 500)


def test_hands_joined_over_the_arch_are_cut_from_the_template_mask():
    """The hands joined over the head are wider than an arm's strip: with the strips taken out,
    what is left of them is cut off from the body above the hole's top and would be the highest
    blob of the mask, a head for the template: it goes too; the head inside the arch stays."""
    mask, arm = _body("over_head")
    hands = np.zeros((H, W), np.uint8)
    cv2.circle(hands, (45, 6), 5, 1, -1)  # 20 cm across over the meeting point
    mask = mask | hands.astype(bool)
    loops = find_loops(mask, S, BODY.upper_arm_r_m)
    assert len(loops) == 1 and loops[0].upper
    tm = template_mask(mask, loops)
    vv, uu = np.mgrid[0:H, 0:W]
    assert not (tm & (vv < 12)).any()  # nothing of the hands or the arch over the hole's top
    head = np.zeros((H, W), np.uint8)
    cv2.circle(head, (45, 21), 4, 1, -1)
    assert (tm | ~(mask & head.astype(bool) & ~arm)).all()  # the head is kept
    n, _ = cv2.connectedComponents(tm.view(np.uint8), connectivity=8)
    assert n == 2  # one body
    # strips alone (no hands wider than them): only the strips go
    mask0, _ = _body("over_head")
    tm0 = template_mask(mask0, find_loops(mask0, S, BODY.upper_arm_r_m))
    assert np.array_equal(tm0, mask0 & ~find_loops(mask0, S, BODY.upper_arm_r_m)[0].strip)


def test_akimbo_arm_beside_the_trunk_is_a_looped_arm():
    """A hand on the hip makes a loop of one arm; the arm lies beside the trunk at its depth (here
    4 cm behind its front plane): resolved (R3 / R4). Without depths it is found, not resolved."""
    mask, arm = _body("akimbo")
    loops, arms = _regions(mask)
    assert len(loops) == 1 and not arms.regions and not arms.contact.any()
    assert any("one arm closing on the body (no depth" in r for r in arms.rejected), arms.rejected
    z, model = _depth(mask, arm, -0.04)
    _akimbo_resolved(mask, arm, z, model)
    _akimbo_resolved(mask, arm, *_depth(mask, arm, 0.02))  # within the slicing's 3 cm: still beside


def test_arm_looped_in_front_of_the_trunk_is_left_to_the_labelling():
    """The same loop with the arm held 15 cm in front of the trunk (an arm held forward, its loop
    closed by a tool or the other hand in front of the body: the sample clip's sword) is no arm
    beside the body: not resolved as a loop (depth slicing and the labelling take it)."""
    mask, arm = _body("akimbo")
    z, model = _depth(mask, arm, 0.15)
    loops, arms = _regions(mask, z, model)
    assert len(loops) == 1 and not arms.regions and not arms.contact.any()
    assert any("15 cm in front of the trunk" in r for r in arms.rejected), arms.rejected
    # a looser threshold (front_m) takes it
    arms = arm_regions(loops, TEMPLATE, SHOULDERS, CROTCH, S, BODY.upper_arm_m, BODY.shoulder_width_m, mask.shape,
                       TRUNK, z, model, front_m=0.2)
    assert list(arms.regions) == [-1]
    # no depth on the strip: not resolved
    z[loops[0].strip] = 0.0
    _, arms = _regions(mask, z, model)
    assert not arms.regions and any("without depth" in r for r in arms.rejected), arms.rejected


def _akimbo_resolved(mask, arm, z, model):
    loops, arms = _regions(mask, z, model)
    assert len(loops) == 1
    assert list(arms.regions) == [-1] and arms.kinds[-1] == "one_arm"
    reg = arms.regions[-1]
    vv, uu = np.mgrid[0:H, 0:W]
    mine = arm & (uu < 36)  # the looped arm outside the trunk
    assert np.count_nonzero(reg & mine) >= 0.7 * np.count_nonzero(mine)
    assert not (reg & (uu > 45)).any()  # nothing of the hanging arm or the trunk's far side
    assert not arms.contact.any()       # the arm closes on the body, not on the other arm
    # the elbow (the arc's point farthest from the axis, Fig. 3.6's r) is on the strip
    far = loops[0].arc_uv[np.argmin(loops[0].arc_uv[:, 0])]
    assert abs(far[0] - 22) <= 3 and abs(far[1] - 47) <= 3


def test_a_hole_between_the_legs_is_no_arm():
    mask, _ = _body(legs="knees_touching")
    loops, arms = _regions(mask)
    assert len(loops) == 1 and not loops[0].upper
    assert not arms.any and "below the crotch line" in arms.rejected[0]
    assert template_mask(mask, loops) is mask
    # with the arms over the head too, only the arm loop is taken
    mask2, _ = _body("over_head", legs="knees_touching")
    loops2, arms2 = _regions(mask2)
    assert len(loops2) == 2 and set(arms2.regions) == {-1, 1} and len(arms2.rejected) == 1


def test_a_hole_in_the_chest_is_no_loop():
    mask, _ = _body(chest_hole=4)  # 8 cm wide: ringed by the trunk (15 cm either side), no thin strip
    assert find_loops(mask, S, BODY.upper_arm_r_m) == ()
    mask, _ = _body(chest_hole=11)  # 22 cm wide: two strips of trunk beside it, inside the torso
    loops, arms = _regions(mask)
    assert len(loops) == 1 and not arms.any and "inside the trunk" in arms.rejected[0]
    assert template_mask(mask, loops) is mask  # not at the top of the silhouette


def test_a_hole_far_from_the_shoulders_is_no_arm():
    mask, _ = _body("over_head")
    loops = find_loops(mask, S, BODY.upper_arm_r_m)
    far = (np.array([45.0, 120.0]), np.array([46.0, 120.0]))
    arms = arm_regions(loops, TEMPLATE, far, CROTCH + [0, 60], S, BODY.upper_arm_m, BODY.shoulder_width_m, mask.shape)
    assert not arms.any and "from the shoulders" in arms.rejected[0]


def test_small_holes_and_tiny_masks():
    mask, _ = _body()
    mask[50:52, 44:46] = False  # 2 x 2 px: a sensor hole the segmentation did not fill
    assert find_loops(mask, S, BODY.upper_arm_r_m) == ()
    assert find_loops(np.zeros((2, 2), bool), S, BODY.upper_arm_r_m) == ()
    assert find_loops(np.zeros((20, 20), bool), S, BODY.upper_arm_r_m) == ()
    assert LoopArms({}, np.zeros((3, 3), bool), {}).summary() == {"arms": {}, "rejected": []}


def _fit(poly, uv, elbow, wrist_reliable=False):
    joints = np.array([poly[0], elbow, poly[-1]], np.float64)
    return LimbFit(joints, poly[-1].copy(), np.array([True, True, wrist_reliable]), poly, uv, 0.5, 100, 1.0,
                   notes=[], reliable=np.array([True, True, wrist_reliable]))


def test_wrist_at_contact():
    l2 = BODY.forearm_m
    poly = np.array([[0.0, 0.0, 2.0], [0.1, -0.15, 2.0], [0.2, -0.3, 2.0], [0.15, -0.3 - 0.9 * l2, 2.0],
                     [0.1, -0.3 - 1.05 * l2, 2.0]])
    uv = np.array([[10.0, 10], [15, 2], [20, -5], [17, -18], [15, -22]])
    contact = np.zeros((40, 40), bool)
    contact[0, 17] = True  # pixel (u 17, v 0) nearest to vertex 3... after the shift below
    uv = uv + [0, 18]
    f = _fit(poly, uv, poly[2])
    assert wrist_at_contact(f, contact, l2)
    np.testing.assert_allclose(f.joints[2], poly[3])
    assert f.reliable[2] and "end at contact" in f.notes
    # without a contact (an arm closing on the body): the line's last vertex
    f = _fit(poly, uv, poly[2])
    assert wrist_at_contact(f, None, l2) and np.allclose(f.joints[2], poly[4])
    # a reliable wrist is kept; a wrist at an impossible distance from the elbow is not placed
    f = _fit(poly, uv, poly[2], wrist_reliable=True)
    assert not wrist_at_contact(f, None, l2) and np.allclose(f.joints[2], poly[4])
    f = _fit(poly, uv, poly[4])
    assert not wrist_at_contact(f, None, l2) and not f.reliable[2]
    assert not wrist_at_contact(None, None, l2)


@pytest.mark.parametrize("arms", ["over_head", "akimbo"])
def test_loop_finder_is_deterministic_and_ignores_the_template_side(arms):
    mask, _ = _body(arms)
    a, b = find_loops(mask, S, BODY.upper_arm_r_m), find_loops(mask.copy(), S, BODY.upper_arm_r_m)
    assert len(a) == len(b) == 1
    np.testing.assert_array_equal(a[0].strip, b[0].strip)
    # mirrored image: the mirrored strip
    m = find_loops(mask[:, ::-1].copy(), S, BODY.upper_arm_r_m)
    np.testing.assert_array_equal(m[0].strip, a[0].strip[:, ::-1])


def test_head_caught_on_the_arms_is_refitted_only_into_the_arch():
    from depth_mocap.core.detect.loops import head_on_loop, head_under_loop

    mask, _ = _body("over_head")
    loops = find_loops(mask, S, BODY.upper_arm_r_m)
    r = 4.0
    assert head_on_loop(loops, np.array([45.0, 6.0]))        # on the hands over the head
    assert head_on_loop(loops, np.array([45.0, 2.0])) == "above"   # above the arch
    assert not head_on_loop(loops, np.array([45.0, 21.0]))   # the head itself, inside the arch
    assert not head_on_loop(loops, np.array([45.0, 50.0]))   # on the chest
    assert not head_on_loop(loops, np.array([np.nan, 1.0]))
    assert head_under_loop(loops, np.array([45.0, 21.0]), r)
    assert not head_under_loop(loops, np.array([45.0, 45.0]), r)  # sunk onto the chest
    assert not head_under_loop(loops, np.array([45.0, 5.0]), r)   # still over the hole's top
    # one hand on the hip: nothing at the top of the silhouette to refit for
    mask, _ = _body("akimbo")
    loops = find_loops(mask, S, BODY.upper_arm_r_m)
    assert not head_on_loop(loops, np.array([45.0, 21.0])) and not head_on_loop(loops, np.array([30.0, 40.0]))


@pytest.mark.slow
def test_sample_clip_sword_arm_is_no_loop_on_the_body(sample_clip):
    """The sample clip (CMU 02_07) holds the sword forward with both hands in frames 109-135: the
    left arm, the sword and the right hand close a loop in front of the body that looks like a
    hand on the hip in the silhouette. Its strip lies 9-23 cm in front of the trunk: not resolved
    as a looped arm (resolved as one, its wrist would go to the far hand, a forearm's length off),
    so the left wrist there stays within the issue's 4 cm."""
    from depth_mocap.core.clip import open_clip
    from depth_mocap.core.detect import DetectConfig, track_clip
    from depth_mocap.core.progress import drain

    track = drain(track_clip(open_clip(sample_clip), DetectConfig()))
    gt = np.load(sample_clip / "ground_truth.npz")
    G, GV = gt["keypoints_cam_m"], gt["keypoints_visible"]
    a, b = 112, 126
    front = 0
    for f in track.frames[a:b]:
        loops = f.diagnostics.get("loops") or {"arms": {}, "rejected": []}
        assert not any(v["kind"] == "one_arm" for v in loops["arms"].values()), (f.index, loops)
        front += any("in front of the trunk" in r for r in loops["rejected"])
    assert front == b - a  # every frame's loop found and told from a hand on the hip
    P, V = track.points()[a:b, 6], track.visible()[a:b, 6]  # the left wrist, the arm of the loop
    m = V & GV[a:b, 6]
    assert m.sum() >= 0.9 * GV[a:b, 6].sum()
    assert float(np.median(np.linalg.norm(P[m] - G[a:b, 6][m], axis=1))) < 0.04

"""Frame-by-frame dense tracking: LP-ICP (thesis Ch. 5) and its plain-ICP baseline.

Per frame (Fig. 5.1): the detector (Ch. 3) segments the subject and gives the head / trunk
key-points; the subject's points are split into depth-homogeneous segments (:mod:`.segments`);
the segments are labelled by the LP of Eq. 5.1-5.6 (:mod:`.labeling`) with costs from the model
surface at the predicted pose and the head, trunk, reach and depth-slicing constraints; then the
model is fitted to the labelled points (:mod:`.icp`) and the result predicts the next frame
("the result of the second component, in turn, is used to initiate the first component for the
next frame", Sec. 5.4). The first pose comes from the key-points (C-CLIK, Ch. 4), as the thesis
starts from a T-pose. ``method="icp"`` replaces the labeling by nearest-part correspondences.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..camera import Intrinsics
from ..errors import ConfigError
from ..human.clik import ClikConfig, ClikSolver
from ..human.kinematics import forward_kinematics
from ..human.model import BodyDimensions, HumanModel, HumanPose
from ..kin.so3 import exp_so3, log_so3, matrix_to_quat_wxyz
from ..keypoints import KEYPOINT_INDEX as K, FrameKeypoints
from .icp import FitConfig, FitResult, fit_pose
from .labeling import LabelingConfig, LabelingResult, label_segments, segment_costs, segment_samples
from .segments import PersonCloud, segment_cloud
from .skin import SkinModel, girth_from_calibration

__all__ = ["DenseConfig", "DenseFrame", "DenseTracker", "person_cloud", "labeling_constraints", "feature_part_distances",
           "METHODS"]

METHODS = ("lpicp", "icp", "fused")
ANCHOR_NAMES = ("head", "waist", "left_shoulder", "right_shoulder", "left_hip", "right_hip")
_ANCHORS = np.zeros(14, dtype=bool)
_ANCHORS[[K[n] for n in ANCHOR_NAMES]] = True
#: key-points a frame must show (one of them on the trunk) for the first pose to stand on
MIN_SEEN = 3
#: a trunk or head length measured on one frame's key-points is used only within this fraction of
#: its proportion of the stature
TRUNK_SLACK = 0.3


@dataclass(frozen=True)
class DenseConfig:
    """Settings of :class:`DenseTracker`."""

    method: str = "lpicp"
    body: str = "full"
    max_points: int = 2000               # the subject's points are thinned to about this many
    fit_points: int = 700                # of which at most this many (evenly spaced) enter the fit
    segment_extent_m: float = 0.06       # recursive 2-means: split above this spatial spread
    segment_depth_std_m: float = 0.02    # ... or this depth spread
    alpha_per_m: float = 20.0            # w_e = exp(-alpha d_e) (thesis: 20)
    velocity_prediction: float = 0.5     # fraction of the last frame's motion carried into the prediction
    min_init_keypoints: int = 9          # visible key-points (with head + shoulders) of a full view: the
    #                                      model is scaled on the first such frame (any 3 seen start it)
    feature_costs: bool = True           # detected limbs also propose labels (see feature_part_distances)
    anchor_weight: float = 0.0           # detected head / trunk key-points in the fit (0 = dense only, the thesis)
    upper_cut_m: float = 0.10            # upper-body mode: points more than this below the waist are left out
    # fusion (Ch. 6)
    fused_fit_iterations: int = 3        # local optimisation of each hypothesis (Eq. 6.9), and of the MAP
    ik_iterations: int = 8               # C-CLIK steps of each key-point hypothesis (Eq. 6.6, Table 6.2)
    n_samples: int = 1                   # L2: samples of the last posterior (Sec. 6.3)
    # M of Eq. 6.16-6.18: the posterior's modes carried to the next frame. 1 by default: on the three
    # accuracy clips and the sample, M = 2 changes nothing on three and makes the broad subject's clip
    # worse (median 2.86 against 3.15 cm, p90 8.9 against 10.5 cm: the weaker mode widens the prior)
    modes: int = 1
    mode_separation_m: float = 0.04      # a mode this close (key-point RMS) to a stronger one merges into it
    sample_scale: float = 0.5            # their spread, a fraction of the prior's
    tracking_sigma_m: float = 0.02       # per-point noise of the tracking error (Eq. 6.11)
    independent_points: float = 50.0     # points treated as independent in Eq. 6.11 (the rest correlate)
    prior_root_m: float = 0.08           # W of Eq. 6.8 per frame: root translation
    prior_rot_rad: float = 0.25          # ... root rotation
    prior_joint_rad: float = 0.5         # ... each joint
    adaptive: bool = True                # fewer hypotheses while the last MAP explains the data well ...
    steady_error_m: float = 0.025        # ... i.e. its tracking error (RMS, Eq. 6.10) is below this
    rest_every: int = 15                 # q^2 (from the rest pose) every this many frames ...
    rest_error_m: float = 0.035          # ... and whenever the MAP's tracking error exceeds this
    labeling: LabelingConfig = field(default_factory=LabelingConfig)
    fit: FitConfig = field(default_factory=FitConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.modes, int) or not 1 <= self.modes <= 8:
            raise ConfigError("DenseConfig.modes must be an int of 1-8")
        if self.method not in METHODS:
            raise ConfigError(f"DenseConfig.method must be one of {METHODS}, got {self.method!r}")
        if self.body not in ("full", "upper"):
            raise ConfigError(f"DenseConfig.body must be 'full' or 'upper', got {self.body!r}")
        if not isinstance(self.max_points, int) or self.max_points < 50:
            raise ConfigError("DenseConfig.max_points must be an int of at least 50")
        if not 0.0 <= self.velocity_prediction <= 1.0:
            raise ConfigError("DenseConfig.velocity_prediction must lie in [0, 1]")
        if not (np.isfinite(self.upper_cut_m) and self.upper_cut_m >= 0):
            raise ConfigError("DenseConfig.upper_cut_m must be a distance of 0 m or more")


@dataclass(frozen=True, eq=False)
class DenseFrame:
    """Result of one frame: ``pose`` (None before initialisation or without a person),
    ``keypoints_m`` (14, 3) model key-points (NaN without a pose), ``detection`` the detector's
    :class:`FrameKeypoints`, ``fit`` / ``labeling`` (None when not run), ``source`` ('init', 'fit',
    'none', or for ``fused`` the winning hypothesis: 'features', 'no_elbows', 'rest', 'temporal',
    'mode' (another mode of the last posterior), 'sample'), ``timing_s`` per stage, ``hypotheses``
    (fused)."""

    pose: HumanPose | None
    keypoints_m: np.ndarray
    detection: FrameKeypoints
    fit: FitResult | None
    labeling: LabelingResult | None
    source: str
    timing_s: dict
    hypotheses: tuple = ()               # fused: (name, tracking error RMS m, log posterior weight) each


def person_cloud(grid, seg, max_points: int) -> PersonCloud | None:
    """The subject's points of a detector work grid (``core.detect.grid.WorkGrid``) and
    segmentation, thinned to about ``max_points`` by a regular pixel stride."""
    if seg is None or not seg.found:
        return None
    vv, uu = np.nonzero(seg.mask)
    if len(vv) == 0:
        return None
    z = grid.depth_m[vv, uu].astype(np.float64)
    ok = z > 0
    vv, uu, z = vv[ok], uu[ok], z[ok]
    stride = int(np.ceil(np.sqrt(len(z) / max_points))) if len(z) > max_points else 1
    if stride > 1:
        keep = (vv % stride == 0) & (uu % stride == 0)
        vv, uu, z = vv[keep], uu[keep], z[keep]
    pts = np.stack([grid.ray_x[uu] * z, grid.ray_y[vv] * z, z], 1)
    shape = (int(seg.mask.shape[0] + stride - 1) // stride, int(seg.mask.shape[1] + stride - 1) // stride)
    return PersonCloud(pts, np.stack([vv // stride, uu // stride], 1), shape)


_LIMB_CHAINS = {"left_arm": ("left_shoulder", "left_elbow", "left_wrist"),
                "right_arm": ("right_shoulder", "right_elbow", "right_wrist"),
                "left_leg": ("left_hip", "left_knee", "left_ankle"),
                "right_leg": ("right_hip", "right_knee", "right_ankle")}


def _detection_trusted(det: FrameKeypoints) -> bool:
    """Whether the detection may propose labels: not when its trunk template fit poorly."""
    return not det.diagnostics.get("template_poor", False)


def feature_part_distances(skin: SkinModel, detection: FrameKeypoints, points_m: np.ndarray) -> np.ndarray:
    """(N, M) distance of each point to each limb as the detector sees it (the segments between its
    visible key-points, minus the limb's skin radius; inf for parts without two visible key-points).

    Used as an alternative cost in Eq. 5.1 (the smaller of model and detection wins), so a limb that
    moved faster than the prediction is still labelled where the detector found it: the feature
    constraints of Sec. 5.2.1 (depth slicing, skin colour) generalised to every detected limb."""
    P = np.asarray(points_m, dtype=np.float64)
    out = np.full((len(P), skin.n_parts), np.inf)
    vis = detection.visible & np.isfinite(detection.points_cam_m).all(1)
    kp = detection.points_cam_m
    for part, chain in _LIMB_CHAINS.items():
        if part not in skin.part_names:
            continue
        j = skin.part_names.index(part)
        r = float(skin.radius_m[skin.part == j].mean())
        for a, b in zip(chain[:-1], chain[1:]):
            ia, ib = K[a], K[b]
            if not (vis[ia] and vis[ib]):
                continue
            d = kp[ib] - kp[ia]
            t = np.clip(((P - kp[ia]) @ d) / max(float(d @ d), 1e-12), 0.0, 1.0)
            dist = np.abs(np.linalg.norm(P - (kp[ia] + t[:, None] * d), axis=1) - r)
            out[:, j] = np.minimum(out[:, j], dist)
    return out


def labeling_constraints(model: HumanModel, skin: SkinModel, state, centres_m: np.ndarray,
                         detection: FrameKeypoints | None, cfg: LabelingConfig) -> np.ndarray:
    """(n, M) bool: parts a segment (centre ``centres_m`` (n, 3)) cannot be (Sec. 5.2.1 / 5.2.2)."""
    n, M = len(centres_m), skin.n_parts
    fb = np.zeros((n, M), dtype=bool)
    if n == 0:
        return fb
    names = skin.part_names
    dist = skin.part_distances(state, centres_m)                                  # (n, M)
    kp = state.keypoints_m.copy()
    if detection is not None:
        vis = detection.visible & np.isfinite(detection.points_cam_m).all(1)
        for nm in ("head", "left_shoulder", "right_shoulder", "left_hip", "right_hip"):
            if vis[K[nm]]:
                kp[K[nm]] = detection.points_cam_m[K[nm]]
    head_r = float(skin.radius_m[list(skin.names).index("head")])
    ih = names.index("head")
    fb[:, ih] = (np.linalg.norm(centres_m - kp[K["head"]], axis=1) > cfg.head_radius_factor * head_r) & \
        (dist[:, ih] > cfg.head_radius_factor * head_r)
    it = names.index("torso")
    fb[:, it] = dist[:, it] > cfg.trunk_margin_m
    d = model.dims
    arm = (d.upper_arm_m + d.forearm_m + d.hand_m) * cfg.reach_factor
    leg = (d.thigh_m + d.shin_m) * 1.05 * cfg.reach_factor
    for side in ("left", "right"):
        fb[:, names.index(f"{side}_arm")] = np.linalg.norm(centres_m - kp[K[f"{side}_shoulder"]], axis=1) > arm
        if f"{side}_leg" in names:
            fb[:, names.index(f"{side}_leg")] = np.linalg.norm(centres_m - kp[K[f"{side}_hip"]], axis=1) > leg
    # depth slicing: well in front of the trunk surface, facing the camera -> a limb
    m = skin.match(state, centres_m, np.full(n, it))
    ray = centres_m / np.linalg.norm(centres_m, axis=1, keepdims=True)
    front = (m.distance_m > cfg.slice_front_m) & ((m.normal * -ray).sum(1) > 0.3)
    fb[front, it] = True
    return fb


class DenseTracker:
    """Track a subject frame by frame with LP-ICP (or plain ICP); owns a key-point detector."""

    def __init__(self, intrinsics: Intrinsics, config: DenseConfig | None = None, detect_config=None,
                 clik_config: ClikConfig | None = None) -> None:
        from ..detect import DetectConfig, KeypointDetector

        self.config = DenseConfig() if config is None else config
        if not isinstance(self.config, DenseConfig):
            raise ConfigError(f"config must be a DenseConfig, got {type(self.config).__name__}")
        dc = DetectConfig(body=self.config.body) if detect_config is None else detect_config
        self.detector = KeypointDetector(intrinsics, dc)
        self.clik_config = ClikConfig(body=self.config.body) if clik_config is None else clik_config
        self.model: HumanModel | None = None
        self.skin: SkinModel | None = None
        self.pose: HumanPose | None = None
        self._prev_pose: HumanPose | None = None
        self._solver: ClikSolver | None = None
        self._rest_solver: ClikSolver | None = None
        self._rng = np.random.default_rng(0)
        self._model_from = (False, False)   # (built from a full view, with the detector's calibration)
        self._frames_since_rest = 0
        self._last_error = 0.0
        #: the posterior of the last frame (Eq. 6.17): [(mode pose mu_j, weight pi_j)], the MAP first
        self._modes: list[tuple[HumanPose, float]] = []

    @property
    def posterior(self) -> list[tuple[HumanPose, float]]:
        """The fused tracker's posterior after the last frame (Eq. 6.17): its modes and weights, the
        MAP first (one mode while tracking is steady or with ``DenseConfig.modes == 1``)."""
        return list(self._modes) if self._modes else ([] if self.pose is None else [(self.pose, 1.0)])

    def _dims(self, det: FrameKeypoints) -> BodyDimensions:
        """Segment lengths: limbs and shoulder / hip widths from the detector's T-pose / open-frame
        calibration, trunk, head and hip drop from the key-points of the initialisation frame
        (their T-pose distances), else by proportion.

        The calibration's own trunk heights are not used: mapped onto the model they gave a trunk
        ~25 % too long on the sample clip (0.43 m against 0.39 m in the ground truth) and the dense
        fit lost the subject; the proportions (0.34 m) cost 1 cm of median error (3.3 against
        2.4 cm with the key-point distances)."""
        from ..human.model import fit_body_dimensions

        try:
            kd = fit_body_dimensions(det.points_cam_m[None], det.visible[None], min_frames=1)
        except ConfigError:
            kd = None
        cal = self.detector.calibration
        if cal is None:
            # no measured body yet: the key-points' lengths where they make a body of the stature
            # the detector assumes (its guess from the silhouette, else the default), else proportions
            prop = BodyDimensions.from_height(self.detector._body().height_m)
            if kd is not None and all((1 - TRUNK_SLACK) * getattr(prop, k) <= getattr(kd, k) <= (1 + TRUNK_SLACK)
                                      * getattr(prop, k) for k in ("torso_m", "head_m", "shoulder_width_m")):
                return kd
            return prop
        trunk = {} if kd is None else {"torso_m": kd.torso_m, "hip_drop_m": kd.hip_drop_m, "head_m": kd.head_m}
        # one frame's trunk key-points can be far off (a waist guessed low, hips at a cut-off border):
        # trunk lengths more than TRUNK_SLACK from the stature's proportions are not a body
        prop = BodyDimensions.from_height(cal.height_m)
        if any(not (1 - TRUNK_SLACK) * getattr(prop, k) <= v <= (1 + TRUNK_SLACK) * getattr(prop, k)
               for k, v in trunk.items() if k != "hip_drop_m"):
            trunk = {}
        for extra in (trunk, {}):
            try:
                return BodyDimensions.from_lengths(
                    upper_arm_m=cal.upper_arm_m, forearm_m=cal.forearm_m, hand_m=cal.hand_m, thigh_m=cal.thigh_m,
                    shin_m=cal.shin_m, shoulder_width_m=cal.shoulder_width_m, hip_width_m=cal.hip_width_m, **extra)
            except ConfigError:
                continue
        return BodyDimensions.from_height(cal.height_m)

    def _full_view(self, det: FrameKeypoints) -> bool:
        """Whether ``det`` shows enough of the subject to measure it: head, both shoulders and at
        least ``min_init_keypoints`` key-points (all 7 upper-body ones in upper-body mode)."""
        vis = det.visible & np.isfinite(det.points_cam_m).all(1)
        return int(vis.sum()) >= min(self.config.min_init_keypoints, 7 if self.config.body == "upper" else 14) and \
            bool(vis[[K["head"], K["left_shoulder"], K["right_shoulder"]]].all())

    def _build_model(self, det: FrameKeypoints) -> None:
        self.model = HumanModel.build(self._dims(det), self.config.body)
        cal = self.detector.calibration
        self.skin = SkinModel.build(self.model, None if cal is None else girth_from_calibration(cal))
        self._solver = self._rest_solver = None
        self._model_from = (self._full_view(det), cal is not None)

    def _initialise(self, det: FrameKeypoints) -> HumanPose | None:
        """The first pose, from whatever the detector sees: at least ``MIN_SEEN`` key-points, one of
        them on the trunk (head, waist or a shoulder) to stand the model on. A partial view (upper
        body only, side-on, legs out of the image) initialises too: the model is scaled from what
        is seen (else by proportion, :meth:`_dims`) and rebuilt once a frame shows the subject in
        full view (:meth:`_maybe_rescale`); the joints of parts not seen start at the best of the
        multi-start configurations (rest, T-pose, arms forward / raised) and stay predicted, at the
        detector's low confidence, until they are seen."""
        from ..human.solve import initialise_multistart

        vis = det.visible & np.isfinite(det.points_cam_m).all(1)
        if int(vis.sum()) < MIN_SEEN or not vis[[K["head"], K["waist"], K["left_shoulder"], K["right_shoulder"]]].any():
            return None
        self._build_model(det)
        solver = ClikSolver(self.model, self.clik_config)
        w = np.where(vis & self.model.keypoint_active, 1.0, 0.0)
        if not w.any():
            return None
        initialise_multistart(solver, np.nan_to_num(det.points_cam_m), w)
        return solver.pose

    def _maybe_rescale(self, det: FrameKeypoints) -> None:
        """Refine as more is seen: a model scaled on a partial view (or before the detector's body
        calibration existed) is rebuilt from the first frame that shows the subject in full view
        (or once the calibration appears); the pose's joint angles carry over."""
        full_before, cal_before = self._model_from
        full_now, cal_now = self._full_view(det), self.detector.calibration is not None
        if (full_now and not full_before) or (cal_now and not cal_before):
            self._build_model(det)

    def _predict(self) -> HumanPose:
        """Constant-velocity prediction damped by ``velocity_prediction``: joints and root position
        linearly, the root rotation by the relative rotation of the last frame (never by differences of
        rotation vectors, which jump near pi - and facing the camera is a rotation by pi)."""
        cur, prev, a = self.pose, self._prev_pose, self.config.velocity_prediction
        if prev is None or a <= 0:
            return cur
        R_rel = cur.R_world_pelvis @ prev.R_world_pelvis.T
        R = exp_so3(a * log_so3(R_rel)) @ cur.R_world_pelvis
        p = cur.root_pos_m + a * (cur.root_pos_m - prev.root_pos_m)
        q = self.model.clamp_joints(cur.joint_angles_rad + a * (cur.joint_angles_rad - prev.joint_angles_rad))
        return HumanPose(p, matrix_to_quat_wxyz(R), q)

    def _labels(self, cloud: PersonCloud, det: FrameKeypoints, poses: list, timing: dict):
        """Point labels of ``cloud``: LP labeling (Sec. 5.2.2) with costs from the model surface at the
        given poses (the smallest distance over them) and the detected limbs, or nearest-part labels
        of the first pose for plain ICP. Returns (labels (N,), LabelingResult or None).

        When the detector's trunk template fit poorly (``template_poor``: a deep forward bend, the
        trunk lost) the detected limbs propose no labels (no feature costs): its wrong trunk otherwise
        takes the labels, and with them every hypothesis' fit (CMU 02_10, picking up a suitcase,
        Kinect v2: fused p90 36 -> 13 cm). The constraints keep its head, shoulders and hips: leaving
        them out too was measured worse (p90 27 cm)."""
        t1 = time.perf_counter()
        trusted = _detection_trusted(det)
        states = [forward_kinematics(self.model, p) for p in poses]
        if self.config.method == "icp":
            labels = np.argmin(self.skin.part_distances(states[0], cloud.points_m), axis=1)
            timing["labeling"] += time.perf_counter() - t1
            return labels, None
        seg = segment_cloud(cloud, self.config.segment_extent_m, self.config.segment_depth_std_m,
                            alpha_per_m=self.config.alpha_per_m)
        t2 = time.perf_counter()
        timing["segments"] += t2 - t1
        lc = self.config.labeling
        idx, valid = segment_samples(seg, lc.samples_per_segment)
        Ps = cloud.points_m[idx.reshape(-1)]
        dist = np.min([self.skin.part_distances(st, Ps) for st in states], axis=0)
        if self.config.feature_costs and trusted:
            dist = np.minimum(dist, feature_part_distances(self.skin, det, Ps))
        costs = segment_costs(seg, dist.reshape(idx.shape + (-1,)), valid, lc.cost_cap_m)
        fb = labeling_constraints(self.model, self.skin, states[0], seg.centre_m, det, lc)
        res = label_segments(seg, costs, fb, lc)
        timing["labeling"] += time.perf_counter() - t2
        return res.point_label, res

    def _fit(self, start: HumanPose, P: np.ndarray, labels: np.ndarray, det: FrameKeypoints,
             iterations: int | None = None) -> FitResult:
        fc, kp_t, kp_w = self.config.fit, None, None
        if iterations is not None:
            fc = dataclasses.replace(fc, iterations=iterations)
        if self.config.anchor_weight > 0:
            # the thesis tracks head and trunk with specialised modules (Sec. 5.2.1); their key-points
            # may also anchor the fit, weighted by the detector's confidence
            kp_w = np.where(det.visible & _ANCHORS, det.confidence, 0.0)
            if kp_w.any():
                kp_t = det.points_cam_m
                fc = dataclasses.replace(fc, keypoint_weight=self.config.anchor_weight)
        return fit_pose(self.model, self.skin, start, P, labels, fc, kp_t, kp_w)

    def process(self, depth_m: np.ndarray, time_s: float = 0.0, index: int = 0) -> DenseFrame:
        """One frame: detection, then labeling and fitting from the predicted pose (``fused``: from
        every hypothesis of :meth:`_hypotheses`, keeping the MAP)."""
        t0 = time.perf_counter()
        det = self.detector.process(depth_m, time_s, index)
        timing = {"detect": time.perf_counter() - t0, "segments": 0.0, "labeling": 0.0, "fit": 0.0,
                  "hypotheses": 0.0}
        nan = np.full((14, 3), np.nan)
        if not det.person_found:
            return DenseFrame(None, nan, det, None, None, "none", timing)
        if self.pose is None:
            pose = self._initialise(det)
            if pose is None:
                return DenseFrame(None, nan, det, None, None, "none", timing)
            self.pose, self._prev_pose, self._modes = pose, None, []
            kp = forward_kinematics(self.model, pose).keypoints_m
            return DenseFrame(pose, kp, det, None, None, "init", timing)
        self._maybe_rescale(det)
        cloud = person_cloud(*self.detector.last_segmentation(), self.config.max_points)
        if cloud is not None and self.config.body == "upper":
            cloud = self._upper_body_points(cloud)
        if cloud is None or len(cloud) < 30:
            kp = forward_kinematics(self.model, self.pose).keypoints_m
            return DenseFrame(self.pose, kp, det, None, None, "none", timing)
        pred = self._predict()
        if self.config.method == "fused":
            return self._process_fused(det, cloud, pred, timing)
        labels, lab_res = self._labels(cloud, det, [pred], timing)
        P, labels = self._thin(cloud.points_m, labels)
        t3 = time.perf_counter()
        fit = self._fit(pred, P, labels, det)
        timing["fit"] = time.perf_counter() - t3
        self._prev_pose, self.pose = self.pose, fit.pose
        kp = forward_kinematics(self.model, fit.pose).keypoints_m
        return DenseFrame(fit.pose, kp, det, fit, lab_res, "fit", timing)

    def _upper_body_points(self, cloud: PersonCloud) -> PersonCloud:
        """Upper-body mode: the subject's points above ``upper_cut_m`` below the last pose's waist
        (along its trunk axis). The model has no legs there, so the legs' points would otherwise be
        labelled torso or arm and pull the fit down."""
        kp = forward_kinematics(self.model, self.pose).keypoints_m
        waist = kp[K["waist"]]
        up = 0.5 * (kp[K["left_shoulder"]] + kp[K["right_shoulder"]]) - waist
        n = float(np.linalg.norm(up))
        if not np.isfinite(n) or n < 1e-6:
            return cloud
        keep = (cloud.points_m - waist) @ (up / n) > -self.config.upper_cut_m
        return PersonCloud(cloud.points_m[keep], cloud.pixel[keep], cloud.shape)

    def _thin(self, P: np.ndarray, labels: np.ndarray):
        if len(P) > self.config.fit_points:
            sel = np.linspace(0, len(P) - 1, self.config.fit_points).astype(np.int64)
            return P[sel], labels[sel]
        return P, labels

    # -- fusion (Ch. 6) -------------------------------------------------------------------------
    def _ik_hypothesis(self, start: HumanPose, det: FrameKeypoints, drop: tuple = ()) -> HumanPose:
        """Eq. 6.6-6.7: C-CLIK (joint limits and collision avoidance on) from ``start`` towards the
        detected key-points, leaving out ``drop``."""
        if self._solver is None:
            self._solver = ClikSolver(self.model, self.clik_config)
        w = np.where(det.visible & np.isfinite(det.points_cam_m).all(1), det.confidence, 0.0)
        for n in drop:
            w[K[n]] = 0.0
        self._solver.reset(start)
        self._solver.solve(np.nan_to_num(det.points_cam_m), w, iterations=self.config.ik_iterations, tol_m=1e-4)
        return self._solver.pose

    def _rest_start(self, det: FrameKeypoints) -> HumanPose:
        """q^0: the resting pose placed on the detected trunk (Table 6.2, q^2)."""
        vis = det.visible & np.isfinite(det.points_cam_m).all(1)
        if self._rest_solver is None:      # placement only: no solver steps (the IK hypothesis runs them)
            self._rest_solver = ClikSolver(self.model, dataclasses.replace(self.clik_config, init_iterations=0))
        return self._rest_solver.initialize(det.points_cam_m, vis)

    def _log_gauss(self, pose: HumanPose, ref: HumanPose) -> float:
        """log N(pose; ref, W) up to its constant, diagonal W (Eq. 6.8's per-component term; the
        modes' own covariances Lambda_j are left out: W dominates at tracking rates)."""
        c = self.config
        dp = np.linalg.norm(pose.root_pos_m - ref.root_pos_m) / c.prior_root_m
        dr = np.linalg.norm(log_so3(pose.R_world_pelvis @ ref.R_world_pelvis.T)) / c.prior_rot_rad
        dj = (pose.joint_angles_rad - ref.joint_angles_rad) / c.prior_joint_rad
        return -0.5 * float(dp ** 2 + dr ** 2 + (dj[self.model.active_dof[6:]] ** 2).sum())

    def _log_prior(self, pose: HumanPose) -> float:
        """log of the temporal prior of Eq. 6.8: sum_j pi_j N(pose; mu_j, W) over the last posterior's
        modes (the MAP alone when there is one)."""
        if len(self._modes) <= 1:  # one mode: the last MAP (the same number as the sum below)
            return self._log_gauss(pose, self.pose)
        terms = np.array([math.log(max(w, 1e-300)) + self._log_gauss(pose, mu) for mu, w in self._modes])
        top = float(terms.max())
        return top + math.log(float(np.exp(terms - top).sum()))

    def _sample(self, rng: np.random.Generator) -> HumanPose:
        """Sec. 6.3's density sampling: a component j ~ pi, then a pose around its mode mu_j."""
        c = self.config
        modes = self._modes or [(self.pose, 1.0)]
        w = np.array([m[1] for m in modes])
        ref = modes[int(rng.choice(len(modes), p=w / w.sum()))][0] if len(modes) > 1 else modes[0][0]
        s = c.sample_scale
        R = exp_so3(rng.normal(scale=s * c.prior_rot_rad / np.sqrt(3), size=3)) @ ref.R_world_pelvis
        q = self.model.clamp_joints(ref.joint_angles_rad + rng.normal(scale=s * c.prior_joint_rad, size=19) * 0.5)
        p = ref.root_pos_m + rng.normal(scale=s * c.prior_root_m / np.sqrt(3), size=3)
        return HumanPose(p, matrix_to_quat_wxyz(R), q)

    def _posterior_modes(self, map_pose: HumanPose, map_lw: float, cands: list, full: bool) -> list:
        """Eq. 6.16-6.18: the M dominant hypotheses of this frame (weights from their log weights,
        which already hold the observation and the temporal prior), the refined MAP first; a
        hypothesis whose key-points lie within ``mode_separation_m`` (RMS) of a stronger mode is the
        same mode. While tracking is steady (not ``full``) the posterior is the MAP alone."""
        c = self.config
        modes = [(map_pose, map_lw)]
        if full and c.modes > 1:
            kps = [forward_kinematics(self.model, map_pose).keypoints_m]
            for lw, pose in sorted(cands, key=lambda t: -t[0]):
                if len(modes) >= c.modes:
                    break
                kp = forward_kinematics(self.model, pose).keypoints_m
                if all(np.sqrt(np.mean(np.sum((kp - k) ** 2, axis=1))) > c.mode_separation_m for k in kps):
                    modes.append((pose, lw))
                    kps.append(kp)
        lws = np.array([m[1] for m in modes])
        w = np.exp(lws - lws.max())
        w /= w.sum()
        return [(m[0], float(wi)) for m, wi in zip(modes, w)]

    def _tracking_error(self, pose: HumanPose, P: np.ndarray) -> float:
        """Eq. 6.10 as an RMS: distances of the sampled depth points to the closest skin surface."""
        d = np.abs(self.skin.signed_distance(forward_kinematics(self.model, pose), P))
        return float(np.sqrt(np.mean(np.minimum(d, self.config.fit.outlier_m) ** 2)))

    def _process_fused(self, det: FrameKeypoints, cloud: PersonCloud, pred: HumanPose, timing: dict) -> DenseFrame:
        c = self.config
        t0 = time.perf_counter()
        # while the last MAP explained the data well (adaptive), the posterior is one mode and the
        # key-point hypothesis q^1 with the temporal prediction suffice; otherwise every source runs
        full = not c.adaptive or self._last_error > c.steady_error_m
        starts = [("features", self._ik_hypothesis(self.pose, det))]
        if full and (det.visible[[K["left_elbow"], K["right_elbow"]]]).any():     # else q^3 equals q^1
            starts.append(("no_elbows", self._ik_hypothesis(self.pose, det, ("left_elbow", "right_elbow"))))
        self._frames_since_rest += 1
        # q^2 needs a detected key-point to stand on: a frame where the detector found the person but
        # lost the trunk may have none (it then waits for the next frame that has one)
        seen = bool((det.visible & np.isfinite(det.points_cam_m).all(1)).any())
        if seen and (self._frames_since_rest >= c.rest_every or self._last_error > c.rest_error_m):
            starts.append(("rest", self._ik_hypothesis(self._rest_start(det), det)))
            self._frames_since_rest = 0
        starts.append(("temporal", pred))
        if full:  # the other modes of the last posterior (zero-velocity dynamics, Eq. 6.8)
            starts += [("mode", mu) for mu, _ in self._modes[1:]]
        for _ in range(c.n_samples if full else 0):
            starts.append(("sample", self._sample(self._rng)))
        timing["hypotheses"] = time.perf_counter() - t0
        # the key-point hypothesis' surface proposes labels too, unless the detection is not trusted
        lab_poses = [starts[0][1], pred] if _detection_trusted(det) else [pred]
        labels, lab_res = self._labels(cloud, det, lab_poses, timing)
        P, lab = self._thin(cloud.points_m, labels)
        # coarse: every hypothesis refined and scored on a quarter of the points; fine: the MAP alone
        sel = np.arange(0, len(P), 4) if len(P) >= 200 else np.arange(len(P))
        t3 = time.perf_counter()
        best, best_lw, rows, cands = None, -np.inf, [], []
        for name, start in starts:
            fit = self._fit(start, P[sel], lab[sel], det, c.fused_fit_iterations)   # Eq. 6.9
            err = self._tracking_error(fit.pose, P[sel])                           # Eq. 6.10
            # Eq. 6.11-6.13 (observation weight) re-weighted by the temporal prior (Eq. 6.18)
            lw = -c.independent_points * err ** 2 / (2.0 * c.tracking_sigma_m ** 2) + self._log_prior(fit.pose)
            rows.append((name, err, lw))
            cands.append((lw, fit.pose))
            if lw > best_lw:
                best, best_lw, best_name, best_err = fit, lw, name, err
        best = self._fit(best.pose, P, lab, det, c.fused_fit_iterations)
        best_err = self._tracking_error(best.pose, P)
        timing["fit"] = time.perf_counter() - t3
        self._last_error = best_err
        self._modes = self._posterior_modes(best.pose, best_lw, cands, full)
        self._prev_pose, self.pose = self.pose, best.pose
        kp = forward_kinematics(self.model, best.pose).keypoints_m
        return DenseFrame(best.pose, kp, det, best, lab_res, best_name, timing, tuple(rows))

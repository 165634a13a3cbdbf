"""Whether a detector stayed on its subject in a simulated clip with other people in it.

The ground truth of :mod:`core.sim` holds the subject's key-points only; the other people are
rendered with the label ``"person"`` (:data:`core.sim.scene.SCENE_LABELS`). Two facts per clip:

- **pulled key-points** (:func:`pulled_keypoints`): a key-point the detector reports *observed*
  whose pixel lies on another person's label in the exact (noise-free) label image **and** whose
  depth lies within ``depth_tol_m`` of that person's rendered surface there (it sits on that body).
  The depth test keeps two cases apart that share the pixel: the subject's own key-point at the
  edge of its silhouette with a person far behind it, or a subject key-point correctly predicted
  behind a person passing in front, are not pulled; a key-point placed on the other body is.
- **identity** (:func:`subject_identity`): per frame with a person found, whether the detector's
  segmented person is the subject: its centroid (camera frame) is nearer the subject's
  ground-truth centroid than any other person's, and within ``gate_m`` of it.

Both take arrays, so they work on a clip folder (labels written by ``simulate_to_clip(...,
write_labels=True)``) as on frames kept in memory.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import Intrinsics
from .errors import ConfigError

__all__ = ["PulledKeypoints", "PeopleRun", "PeopleClip", "pulled_keypoints", "subject_identity",
           "body_centroids_cam_m", "render_people_scenario", "run_people_scenario"]


@dataclass(frozen=True, eq=False)
class PulledKeypoints:
    """Result of :func:`pulled_keypoints`.

    pulled: (N, 14) bool, observed key-points sitting on another person; on_person_pixel: (N, 14)
    bool, any reported key-point (observed or predicted) whose pixel shows another person (for
    information: a key-point predicted behind a person in front is one); n_observed: observed
    key-points checked.
    """

    pulled: np.ndarray
    on_person_pixel: np.ndarray
    n_observed: int

    @property
    def n_pulled(self) -> int:
        return int(np.count_nonzero(self.pulled))

    @property
    def frames_with_pull(self) -> np.ndarray:
        """Indices of the frames with at least one pulled key-point."""
        return np.flatnonzero(self.pulled.any(axis=1))


def pulled_keypoints(points_cam_m: np.ndarray, visible: np.ndarray, labels: np.ndarray, depth_clean_m: np.ndarray,
                     intrinsics: Intrinsics, person_label: int, depth_tol_m: float = 0.25) -> PulledKeypoints:
    """Observed key-points placed on another person (module notes).

    points_cam_m: (N, 14, 3) detector key-points (OpenCV camera frame, NaN = none); visible: (N, 14)
    bool, observed; labels: (N, H, W) integer label images (-1 = nothing); depth_clean_m: (N, H, W)
    exact rendered depth; person_label: the label id of the other people; depth_tol_m: how close to
    that person's surface a key-point must be to count as on it (key-points are pushed a few
    centimetres into the body they belong to).
    """
    P = np.asarray(points_cam_m, dtype=np.float64)
    V = np.asarray(visible, dtype=bool)
    L = np.asarray(labels)
    D = np.asarray(depth_clean_m, dtype=np.float64)
    if P.ndim != 3 or P.shape[2] != 3 or V.shape != P.shape[:2] or L.shape != D.shape or L.ndim != 3 \
            or L.shape[0] != P.shape[0]:
        raise ConfigError(f"pulled_keypoints needs (N, 14, 3) points, (N, 14) visibility and (N, H, W) labels and "
                          f"depths of the same N; got {P.shape}, {V.shape}, {L.shape}, {D.shape}")
    n, h, w = L.shape
    ok = np.isfinite(P).all(axis=2) & (P[..., 2] > 1e-6)
    z = np.where(ok, P[..., 2], 1.0)
    u = np.rint(intrinsics.fx * np.where(ok, P[..., 0], 0.0) / z + intrinsics.cx).astype(np.int64)
    v = np.rint(intrinsics.fy * np.where(ok, P[..., 1], 0.0) / z + intrinsics.cy).astype(np.int64)
    ok &= (u >= 0) & (u < w) & (v >= 0) & (v < h)
    fi = np.broadcast_to(np.arange(n)[:, None], ok.shape)
    uu, vv = np.where(ok, u, 0), np.where(ok, v, 0)
    lab = L[fi, vv, uu]
    dep = D[fi, vv, uu]
    on = ok & (lab == person_label)
    near = np.abs(P[..., 2] - dep) < depth_tol_m
    pulled = on & near & V
    return PulledKeypoints(pulled, on, int(np.count_nonzero(V & ok)))


def body_centroids_cam_m(positions_world_m: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
    """(N, 3) mean of each frame's standard joints ((N, 22, 3) world) in the OpenCV camera frame."""
    Pw = np.asarray(positions_world_m, dtype=np.float64)
    T_cam_world = np.linalg.inv(np.asarray(T_world_cam, dtype=np.float64))
    pc = Pw @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    return pc.mean(axis=1)


def subject_identity(seg_centroids_cam_m: np.ndarray, subject_cam_m: np.ndarray, others_cam_m, gate_m: float = 0.6
                     ) -> np.ndarray:
    """(N,) int per frame: 1 the segmented person is the subject, 0 nobody was segmented (NaN
    centroid), -1 it is someone else (nearer another person's centroid, or beyond ``gate_m`` of the
    subject's).

    seg_centroids_cam_m: (N, 3) the detector's person centroid (NaN without one); subject_cam_m:
    (N, 3) ground-truth centroid of the subject; others_cam_m: sequence of (N, 3), one per other person.
    """
    S = np.asarray(seg_centroids_cam_m, dtype=np.float64)
    G = np.asarray(subject_cam_m, dtype=np.float64)
    found = np.isfinite(S).all(axis=1)
    d_sub = np.linalg.norm(S - G, axis=1)
    ok = found & (d_sub < gate_m)
    for O in others_cam_m:
        ok &= d_sub < np.linalg.norm(S - np.asarray(O, dtype=np.float64), axis=1)
    return np.where(~found, 0, np.where(ok, 1, -1)).astype(np.int8)


@dataclass(frozen=True, eq=False)
class PeopleRun:
    """One simulated clip with other people, tracked (:func:`run_people_scenario`).

    name: the scenario; seed: the detector's template sampling seed; event: (a, b) clip frames of the
    situation; errors / event_errors: :class:`~.evaluate.KeypointErrors` over the whole clip and over
    the event frames; pulls: :class:`PulledKeypoints`; identity: (N,) :func:`subject_identity`;
    seconds: time spent tracking.
    """

    name: str
    seed: int
    event: tuple[int, int]
    errors: object
    event_errors: object
    pulls: PulledKeypoints
    identity: np.ndarray
    seconds: float

    def row(self) -> dict:
        """The figures of the table in ``docs/multi_person.md``."""
        a, b = self.event
        ev = self.event_errors
        return {"scenario": self.name, "seed": self.seed, "event_frames": f"{a}-{b}",
                "event_found": ev.detection_rate, "event_median_m": ev.median_m,
                "clip_found": self.errors.detection_rate, "clip_median_m": self.errors.median_m,
                "pulled": self.pulls.n_pulled, "frames_other_person": int(np.count_nonzero(self.identity < 0)),
                "frames_nobody": int(np.count_nonzero(self.identity == 0)), "n_frames": len(self.identity)}


@dataclass(frozen=True, eq=False)
class PeopleClip:
    """A scenario rendered once (:func:`render_people_scenario`) to be tracked with several settings.

    scenario; clip: the sensor frames (:class:`~.clip.memory.MemoryClip`); result: the
    :class:`~.sim.SimulationResult` (ground truth); labels / depth_clean_m: (N, H, W) exact label
    images and depths.
    """

    scenario: object
    clip: object
    result: object
    labels: np.ndarray
    depth_clean_m: np.ndarray


def render_people_scenario(scenario) -> PeopleClip:
    """Render ``scenario`` (a :class:`~.sim.scenarios.Scenario`) in memory, with its label images."""
    from .clip.memory import MemoryClip
    from .progress import drain
    from .sim import simulate

    depth, clean, labels = [], [], []

    def keep(f):
        depth.append(f.depth_m)
        clean.append(f.depth_clean_m)
        labels.append(f.label)

    res = drain(simulate(scenario.motion, scenario.config), keep)
    clip = MemoryClip(depth, res.intrinsics, res.fps, np.asarray(res.time_s, dtype=np.float64))
    return PeopleClip(scenario, clip, res, np.stack(labels), np.stack(clean))


def run_people_scenario(scenario, detect_config=None, seed: int = 0) -> PeopleRun:
    """Track ``scenario`` (a :class:`~.sim.scenarios.Scenario`, rendered here, or a :class:`PeopleClip`)
    with :class:`~.detect.KeypointDetector` (template sampling seeded ``seed``) and measure it: the
    detection figures over the clip and its event frames, pulled key-points, identity."""
    import time

    from .detect import DetectConfig, KeypointDetector
    from .evaluate import evaluate_keypoints
    from .keypoints import KEYPOINT_NAMES, UPPER_BODY_KEYPOINTS, KeypointTrack
    from .sim import SCENE_LABELS

    pc = scenario if isinstance(scenario, PeopleClip) else render_people_scenario(scenario)
    sc, clip, res = pc.scenario, pc.clip, pc.result
    cfg = DetectConfig() if detect_config is None else detect_config
    det = KeypointDetector(res.intrinsics, cfg)
    det._rng = np.random.default_rng(seed)
    frames, cents = [], []
    t0 = time.perf_counter()
    for i in range(len(clip)):
        fk = det.process(clip.depth_m(i), float(res.time_s[i]), i)
        frames.append(fk)
        _, seg = det.last_segmentation()
        cents.append(seg.centroid_cam_m if fk.person_found and seg is not None else np.full(3, np.nan))
    seconds = time.perf_counter() - t0
    track = KeypointTrack(float(clip.fps), clip.intrinsics, tuple(frames), cfg.body)
    names = UPPER_BODY_KEYPOINTS if cfg.body == "upper" else KEYPOINT_NAMES
    errors = evaluate_keypoints(track, res.keypoints_cam_m, res.keypoints_visible, names=names)
    a, b = sc.clip_event_frames
    found = np.array([f.person_found for f in frames])
    event = evaluate_keypoints(track.points()[a:b], res.keypoints_cam_m[a:b], res.keypoints_visible[a:b],
                               names=sc.focus or names, visible=track.visible()[a:b], person_found=found[a:b])
    pulls = pulled_keypoints(track.points(), track.visible() & found[:, None], pc.labels, pc.depth_clean_m,
                             res.intrinsics, SCENE_LABELS["person"])
    sub = body_centroids_cam_m(res.standard_positions_world_m, res.T_world_cam)
    others = [body_centroids_cam_m(P, res.T_world_cam) for P in res.other_people_positions_world_m]
    ident = subject_identity(np.stack(cents), sub, others)
    return PeopleRun(sc.name, int(seed), (a, b), errors, event, pulls, ident, seconds)

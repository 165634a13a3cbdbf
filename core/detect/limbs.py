"""Limb detection, labeling and fitting for self-occluded configurations (thesis Sec. 3.2.6-3.2.7).

All arrays are on the working-grid crop of the subject (see :mod:`.grid`). The stage's modules, in
the order the detector runs them:

- :mod:`.limb_names`: the four limbs (label order) and their key-points;
- :mod:`.trunk_surface`: :func:`trunk_depth_model`, the trunk's surface depth ``z(u, v)``, a
  least-squares plane plus a curvature term across the body, refitted without the pixels in front
  of it; it gives the trunk depth behind an arm and the depth of the joint plane;
- :mod:`.depth_slicing`: :func:`depth_slices`, Sec. 3.2.7 step 3: a slicing plane moves from the
  camera towards the trunk; connected blobs in front of it are limb candidates until a blob grows
  too large to be an arm (``R_5``, ``R_6``); the candidates beside the trunk (open arms / legs,
  ``R_1``, ``R_2``: the foreground outside the HNT template) and the split into upper and lower
  body at the crotch line of the waist template (Sec. 3.2.6) are the detector's
  (:mod:`.limb_candidates`);
- :mod:`.limb_labels`: :func:`label_limbs`, the two-slice Bayesian labeling of Eq. 3.16-3.21 and
  the occlusion states of Eq. 3.22-3.23, with the cues beyond the thesis
  (:func:`front_depth_slope`, :func:`geodesic_split`);
- :mod:`.limb_fit`: :func:`fit_limbs` / :func:`fit_limb_geodesic`, the per-limb fit of
  Eq. 3.24-3.25 in 3D along each limb's medial line (:mod:`.limb_start_pixels`,
  :mod:`.limb_medial_line`, :mod:`.limb_joints`).

This module re-exports their public names.
"""
from __future__ import annotations

from .depth_slicing import depth_slices
from .limb_fit import LimbFit, fit_limb_geodesic, fit_limbs
from .limb_labels import (LimbPrediction, capsule_distance, capsule_distances, depth_histogram, front_depth_slope,
                          geodesic_split, label_limbs)
from .limb_names import LIMB_KEYPOINTS, LIMBS
from .limb_start_pixels import limb_sources
from .trunk_surface import TrunkModel, trunk_depth_model

__all__ = ["LIMBS", "LIMB_KEYPOINTS", "TrunkModel", "trunk_depth_model", "depth_slices", "LimbFit",
           "fit_limbs", "fit_limb_geodesic", "limb_sources", "label_limbs", "geodesic_split", "front_depth_slope",
           "capsule_distance", "capsule_distances", "LimbPrediction", "depth_histogram"]

"""Dense model fitting: LP-ICP (thesis Ch. 5) - body surface, segments, LP labeling, fitting."""
from .icp import FitConfig, FitResult, fit_pose, nearest_part_labels
from .labeling import LabelingConfig, LabelingResult, label_segments, segment_costs, segment_samples
from .segments import PersonCloud, Segments, cloud_from_depth, segment_cloud
from .skin import PART_NAMES, UPPER_PART_NAMES, SkinModel, SurfaceMatch, girth_from_calibration
from .dense_clip import DenseResult, dense_track_clip
from .track import METHODS, DenseConfig, DenseFrame, DenseTracker, labeling_constraints, person_cloud

__all__ = [
    "FitConfig", "FitResult", "fit_pose", "nearest_part_labels", "LabelingConfig", "LabelingResult",
    "label_segments", "segment_costs", "segment_samples", "PersonCloud", "Segments", "segment_cloud", "cloud_from_depth", "PART_NAMES",
    "UPPER_PART_NAMES", "SkinModel", "SurfaceMatch", "girth_from_calibration", "METHODS", "DenseConfig", "DenseFrame", "DenseTracker",
    "labeling_constraints", "person_cloud", "DenseResult", "dense_track_clip",
]

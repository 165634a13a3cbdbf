"""Head-neck-trunk (HNT) deformable template (thesis Sec. 3.2.3, Fig. 3.2, Eq. 3.10-3.14): the
template and its score (:mod:`.template_model`) and the search for its configuration
(:mod:`.template_search`). This module re-exports their public names.
"""
from __future__ import annotations

from .template_model import PARAM_NAMES, HNTTemplate
from .template_search import fit_template, thesis_initial_params

__all__ = ["HNTTemplate", "fit_template", "thesis_initial_params", "PARAM_NAMES"]

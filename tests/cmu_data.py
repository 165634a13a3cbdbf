"""Whether the CMU motion-capture takes the simulator-based tests render are present
(``core.sim.scenarios.cmu_dir``): ``CMU_MISSING`` (None, or why not) and the ``needs_cmu`` mark."""
from __future__ import annotations

import pytest

from depth_mocap.core.errors import ConfigError
from depth_mocap.core.sim import scenarios as _scenarios

try:
    _scenarios.cmu_dir()
    CMU_MISSING: str | None = None
except ConfigError as exc:
    CMU_MISSING = str(exc)

needs_cmu = pytest.mark.skipif(CMU_MISSING is not None, reason=str(CMU_MISSING))

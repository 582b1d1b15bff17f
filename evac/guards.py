"""Run-time stability guards: stop a run that has gone numerically wrong (issue: stability).

``Guards.check`` is called by the behaviour layer on every behaviour step with the
alive evacuees' state; it returns None, or the reason the run must stop (the run then
ends with status ``failed`` and the reason in run.json; files written so far stay valid).
"""
from __future__ import annotations

import numpy as np


class Guards:
    def __init__(self, scene, model, dt: float):
        self.scene, self.model, self.dt = scene, model, dt

    def check(self, t: float, xy: np.ndarray, vel: np.ndarray) -> str | None:
        if not (np.isfinite(xy).all() and np.isfinite(vel).all()):
            return f"non-finite evacuee state (NaN or inf) at t = {t:.3f} s"
        return None

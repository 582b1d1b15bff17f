"""Cost of the behaviour layer's force terms, paper against calibrated values (docs/model.md §17):
N evacuees at about 2 /m² walking east with small random velocities, every term's compiled
add() timed over STEPS steps (the crowd moves between steps), interleaved, best of 3 rounds.
Run from the repository root with the project's Python: python3 scenes/calibration/cost.py [N] [KEY=VALUE ...]
(KEY=VALUE: overrides of the calibrated values)."""
import sys
import time
import tomllib

import numpy as np

sys.path.insert(0, ".")
from evac.model.compiled import compile_all  # noqa: E402
from evac.model.forces import StepState, force_terms  # noqa: E402
from evac.model.params import ModelParams, with_overrides  # noqa: E402

N = int(sys.argv[1]) if len(sys.argv) > 1 else 2500
STEPS = 200
with open("evac/model/presets/calibrated.toml", "rb") as f:
    CAL = with_overrides(ModelParams(), tomllib.load(f), "calibrated.toml")
CAL = with_overrides(CAL, dict(a.split("=", 1) for a in sys.argv[2:]), "command line").validate()
rng = np.random.default_rng(1)
L = np.sqrt(N / 2.0)
xy0 = np.column_stack([rng.uniform(0, 2 * L, N), rng.uniform(0, L / 2, N)])
vel0 = np.column_stack([rng.normal(1.0, 0.2, N), rng.normal(0, 0.2, N)])
e = np.tile([1.0, 0.0], (N, 1))
v0 = rng.uniform(0.8, 1.8, N)
alive = np.ones(N, dtype=bool)
idx = np.arange(N)
compile_all()


def time_terms(p):
    terms = force_terms(p, v0, [], "compiled")
    f = np.zeros((N, 2))
    xy = xy0.copy()
    t0 = time.perf_counter()
    for k in range(STEPS):
        s = StepState(0.01 * k, idx, xy, vel0, e, alive, 0.01, 2 * L - xy[:, 0])   # exit at the east end
        for j, t in enumerate(terms):
            t.add(s, f, j == 0)
        xy = xy + 0.01 * vel0
    return (time.perf_counter() - t0) / (STEPS * N) * 1e6, [t.name for t in terms]


best = {}
for _ in range(3):
    for name, p in (("paper", ModelParams()), ("calibrated", CAL)):
        us, names = time_terms(p)
        best[name] = min(best.get(name, np.inf), us)
        best[name + "_terms"] = names
print(f"N = {N}: force terms, compiled, us per evacuee-step: paper {best['paper']:.3f} "
      f"({', '.join(best['paper_terms'])}), calibrated {best['calibrated']:.3f} "
      f"({', '.join(best['calibrated_terms'])}); extra {best['calibrated'] - best['paper']:.3f}")

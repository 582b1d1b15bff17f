"""Every registered strategy under both kernels (docs/model.md §11, §14): one short corridor
run per strategy of every registry (sign policies, count, choice, thrust and pseudo-overlap
rules, and any registry added later), each under the numpy reference and the compiled
kernels; the run files (all but run.json, which has timings) must be byte-identical.
The variants come from the registries, so a new strategy is covered without a change here."""
import dataclasses
import os

import pytest

from evac.model.params import ModelParams, RunParams, with_overrides
from evac.model.registry import REGISTRIES

from conftest import CORRIDOR

KERNELS = ("numpy", "compiled")
BASE_POLICY, THRESHOLD = "B", 6.0   # signs that switch in a short run


def variants() -> list[tuple[str, str, dict, dict]]:
    """(registry key, name, run overrides, model overrides) of every registered strategy; the
    base run (policy B, the model's defaults) once."""
    run_keys = {f.name for f in dataclasses.fields(RunParams)}
    defaults = {**{k: getattr(RunParams(policy=BASE_POLICY), k) for k in run_keys},
                **{f.name: getattr(ModelParams(), f.name) for f in dataclasses.fields(ModelParams)}}
    out, base = [], False
    for reg in REGISTRIES:
        for name in reg.names():
            if defaults.get(reg.key) == name:
                if base:
                    continue
                base = True
            over = {reg.key: name}
            out.append((reg.key, name, over if reg.key in run_keys else {}, {} if reg.key in run_keys else over))
    return out


@pytest.mark.yade
@pytest.mark.slow
@pytest.mark.parametrize("key, name, run_over, model_over", variants(), ids=[f"{v[0]}={v[1]}" for v in variants()])
def test_every_strategy_writes_the_same_run_files_under_both_kernels(tmp_path, key, name, run_over, model_over):
    pytest.importorskip("evac.engine.yade_bridge")
    from evac.model.scene import load_scene
    from evac.run.simulation import simulate
    scene = load_scene(CORRIDOR)
    scene = dataclasses.replace(scene, count=120, model=with_overrides(scene.model, model_over, "parity"))
    for kernel in KERNELS:
        run = RunParams(seed=5, policy=BASE_POLICY, threshold=THRESHOLD, t_max=9.0, trajectories_every=0.5,
                        kernel=kernel)
        meta = simulate(scene, with_overrides(run, run_over, "parity").validate(), str(tmp_path / kernel))
        assert meta["status"] in ("completed", "timeout") and meta["kernel"] == kernel
    files = sorted(f for f in os.listdir(tmp_path / "numpy") if f != "run.json")
    assert files == sorted(f for f in os.listdir(tmp_path / "compiled") if f != "run.json")
    assert {"agents.csv", "exits.csv", "signs.csv", "trajectories.csv"} <= set(files)
    for f in files:
        assert (tmp_path / "numpy" / f).read_bytes() == (tmp_path / "compiled" / f).read_bytes(), f
    exits = [ln.split(",") for ln in (tmp_path / "numpy" / "exits.csv").read_text().splitlines()[1:]]
    assert sum(int(e[1]) for e in exits) > 20, exits      # people got out: the runs did something

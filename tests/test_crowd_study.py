"""./run.sh crowd-study (docs/crowd_forces.md "How the figures depend on the contact stiffness"): the
stiffness scaling (same damping ratio, a stable dt), what stiffer contacts change in YADE (an
impact's overlap as 1/√s, a file's compression as 1/s, its wall load not at all), the overlap
statistics and the document's section."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from evac import columns as C
from evac.engine import yade_bridge
from evac.model.geometry import Rect
from evac.model.params import ModelParams, ParameterError
from evac.model.stability import check_dt, stable_dt
from evac.workflows import crowd_study as W
from postprocess import crowd_study as S


def zeta(k, c, m):
    return c / (2.0 * math.sqrt(k * m))


@pytest.mark.parametrize("factor, n", [(1.0, 1), (10.0, 4), (100.0, 10)])
def test_stiffness_keeps_the_damping_ratio_and_a_stable_dt(factor, n):
    base = ModelParams()
    over, dt, every = W.stiffness(factor, base)
    assert over["kn"] == pytest.approx(9.18e3 * factor) and (every, dt) == (n, pytest.approx(0.01 / n))
    assert zeta(over["kn"], over["cn"], 30.0) == pytest.approx(zeta(base.kn, base.cn, 30.0), rel=1e-12)
    # pair contact, m/2: 1100 / (2 √(9180 · 30))
    assert zeta(base.kn, base.cn, 30.0) == pytest.approx(1.0480, abs=1e-4)
    m = ModelParams(kn=over["kn"], cn=over["cn"])
    lim = stable_dt(m)
    assert lim["governing"] == "squeezed" and dt < lim["min"]
    assert lim["min"] == pytest.approx(stable_dt(base)["min"] / math.sqrt(factor), rel=1e-12)
    check_dt(dt, m)                       # accepted
    assert every * dt == pytest.approx(0.01)   # the behaviour layer's hold time stays 0.01 s
    if factor > 1:
        with pytest.raises(ParameterError, match="squeezed"):
            check_dt(0.01, m)             # the paper's dt is refused with stiffer contacts


def test_build_jobs_names_settings_and_seeds():
    jobs, labels = W.build_jobs(W.SCENES, W.FACTORS, "/tmp/nowhere")
    assert len(jobs) == sum(3 * sc.seeds for sc in W.SCENES)
    by = {j.name: j for j in jobs}
    j = by["rimea09.k100.s01"]
    assert j.run.dt == pytest.approx(0.001) and j.run.behaviour_every == 10 and j.run.t_max == 30.0
    assert j.model_overrides == {"pseudo_cn": 339.0, "kn": pytest.approx(9.18e5), "cn": pytest.approx(1.1e4)}
    assert j.run.forces_every == W.FORCES_EVERY
    assert labels[j.out_dir] == {"scene": "rimea09", "factor": 100.0}
    assert by["corridor.k1.s02"].run.dt == 0.01 and by["corridor.k1.s02"].run.t_max == 120.0


def test_overlap_stats_of_a_hand_made_contacts_table():
    ct = pd.DataFrame({C.T: [0.0] * 6, C.AGENT: range(6), C.F_CONTACT: [0, 100, 200, 300, 400, 0.0],
                       C.F_WALL: 0.0, C.N_CONTACTS: [0, 1, 1, 2, 3, 0],
                       C.OVERLAP_MAX: [0.0, 0.01, 0.02, 0.03, 0.10, 0.0]})
    s = S.overlap_stats(ct, radius=0.2)
    assert s["overlap_max"] == 0.10 and s["overlap_max_frac"] == pytest.approx(0.5)
    assert s["overlap_p99"] == pytest.approx(np.percentile([0.01, 0.02, 0.03, 0.10], 99))
    assert s["overlap_p99"] == pytest.approx(0.03 + 0.97 * 0.07)            # linear interpolation
    assert s["overlap_median"] == pytest.approx(0.025)
    assert s["f_contact_mean"] == pytest.approx(250.0)                        # rows in contact only
    assert s["f_contact_median"] == pytest.approx(250.0)
    assert s["f_contact_p99"] == pytest.approx(300.0 + 0.97 * 100.0)
    # per sample: t = 0 carries 1,000 N in all; add a sample at t = 1 with 200 N, 50 of it on walls
    two = pd.concat([ct, pd.DataFrame({C.T: [1.0], C.AGENT: [0], C.F_CONTACT: [200.0], C.F_WALL: [50.0],
                                       C.N_CONTACTS: [1], C.OVERLAP_MAX: [0.02]})])
    s2 = S.overlap_stats(two, radius=0.2)
    assert s2["load_mean"] == pytest.approx(600.0) and s2["wall_load_mean"] == pytest.approx(25.0)
    none = S.overlap_stats(ct[ct[C.N_CONTACTS] == 0], radius=0.2)
    assert all(math.isnan(v) for v in none.values())


def test_the_document_section_is_replaced_between_its_markers():
    doc = f"# Crowd forces\n\nintro\n\n{W.BEGIN}\nold table\n{W.END}\n\n## Crowd fields\n\nlater\n"
    new = W.replace_section(doc, "new table")
    assert "old table" not in new and f"{W.BEGIN}\nnew table\n{W.END}" in new
    assert new.startswith("# Crowd forces\n\nintro") and new.endswith("## Crowd fields\n\nlater\n")
    assert W.replace_section("# X\n", "t") == f"# X\n\n{W.BEGIN}\nt\n{W.END}\n"


@pytest.mark.yade
def test_stiffer_contacts_in_yade_impact_overlap_as_one_over_root_s():
    """Two evacuees meeting head-on at 0.5 and −0.5 m/s: with k_u ×100, c_u ×10 (the same
    damping ratio) and dt / 10, the deepest overlap is 10 times smaller (the impact's
    dimensionless motion is the same, its length scale v √(m/k)); the peak force 10 times
    larger."""
    out = {}
    for factor in (1.0, 100.0):
        over, dt, _ = W.stiffness(factor, ModelParams())
        m = ModelParams(kn=over["kn"], cn=over["cn"], friction_coefficient=0.0)
        w = yade_bridge.World(m, dt, [], np.array([[0.0, 0.0], [0.45, 0.0]]))
        w.set_velocity(0, (0.5, 0.0))
        w.set_velocity(1, (-0.5, 0.0))
        deepest, peak = [0.0], [0.0]

        def hook(world):
            loads = world.contact_loads()
            deepest[0] = max(deepest[0], float(loads["overlap_max"][0]))
            peak[0] = max(peak[0], float(loads["f_contact"][0]))
        w.run(hook, int(round(0.3 / dt)))
        out[factor] = (deepest[0], peak[0])
    (d1, f1), (d100, f100) = out[1.0], out[100.0]
    assert 0.01 < d1 < 0.05                        # centimetres with the paper's k_u
    assert d1 / d100 == pytest.approx(10.0, rel=0.1)
    assert f100 / f1 == pytest.approx(10.0, rel=0.1)


@pytest.mark.yade
def test_stiffer_contacts_in_yade_file_compression_as_one_over_s_same_wall_load():
    """Five evacuees thrusting at F_g = 174 N in a closed corridor (tests/test_crowd_forces.py):
    at rest the front wall carries 5 F_g = 870 N whatever the stiffness (thrust balance),
    while the overlap with the wall is 5 F_g / k_u: 0.095 m with the paper's k_u, 10 times
    less with k_u ×10."""
    res = {}
    for factor in (1.0, 10.0):
        over, dt, _ = W.stiffness(factor, ModelParams())
        m = ModelParams(kn=over["kn"], cn=over["cn"])
        r, fg, n = m.radius, m.thrust_max, 5
        walls = [Rect(0.0, 0.5, -1.0, 1.0), Rect(0.5, 4.0, 0.25, 0.75), Rect(0.5, 4.0, -0.75, -0.25)]
        w = yade_bridge.World(m, dt, walls, np.array([[0.5 + r + 2 * r * k, 0.0] for k in range(n)]))
        last = {}

        def hook(world):
            world.apply_forces(np.tile([-fg, 0.0], (n, 1)))
            last["loads"] = world.contact_loads()
        w.run(hook, int(round(12.0 / dt)) + 1)
        res[factor] = (float(last["loads"]["f_wall"][0]), float(last["loads"]["overlap_max"][0]))
    for factor, (f_wall, overlap) in res.items():
        assert f_wall == pytest.approx(5 * 174.0, rel=2e-3)
        assert overlap == pytest.approx(5 * 174.0 / (9.18e3 * factor), rel=2e-3)
    assert res[1.0][1] == pytest.approx(0.0948, abs=1e-3)

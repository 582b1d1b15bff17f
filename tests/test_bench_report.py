"""docs/performance.md from bench JSON (docs/performance.md; kernels side by side,
the targets table): the tables hold the measured values."""
import argparse

from evac.workflows.bench import TARGETS, cmd_bench, corridor_toml, format_performance, targets_rows


def _case(n, us, eng, every2=None, kernel=None, split=None, compile_s=None):
    c = {"n": n, "us_per_evacuee_step": us, "cpu_us_per_evacuee_step": us * 0.9,
         "engine_us_per_evacuee_step": eng, "behaviour_us_per_evacuee_step": us - eng,
         "steps_per_s": 1e6 / (us * n), "setup_s": 1.5, "peak_rss_mb": 300.0,
         "split_us_per_evacuee_step": split or {"read state": 0.3, "pseudo-forces": 1.0}}
    if every2 is not None:
        c["us_per_evacuee_step_every2"] = every2
    if kernel is not None:
        c["kernel"], c["compile_s"] = kernel, compile_s
    return c


MACHINE = {"description": "test cpu", "load_before": [0.5, 0, 0], "load_after": [0.7, 0, 0]}


def test_performance_table_rows_and_ratio():
    after = {"machine": MACHINE, "command": "./run.sh bench", "repo": "/x",
             "cases": [_case(250, 4.0, 0.5, every2=2.5), _case(25000, 3.0, 1.0),
                       {"n": 2500, "error": "MemoryError"}],
             "reproduction_wall_s": 300.0, "reproduction_split_s": {"table2": 20.0, "fig6_sweep": 280.0}}
    before = {"machine": MACHINE, "command": "x", "repo": "/before", "cases": [_case(250, 6.0, 0.6)]}
    text = format_performance(after, before)
    assert "| 250 | 4.00 | 3.60 | 0.50 | 8.0 | 2.50 | 1000 | 1.5 | 300 |" in text
    assert "| 25000 | 3.00 | 2.70 | 1.00 | 3.0 |  | 13 |" in text     # no every=2 run at 25,000
    assert "| 2500 | failed: MemoryError |" in text
    assert "| 250 | 6.00 | 5.40 | 0.60 | 10.0 |" in text.split("## After")[0]
    assert "Table 2 (10 trials per policy) 20 s + Fig. 6 sweep (310 runs) 280 s = 300 s" in text
    # split: the parts and the rest of the hook (behaviour minus the parts)
    assert "| 250 | 0.30 | 1.00 | 2.20 |" in text
    # JSON from before the kernel option: its cases count as the numpy kernel, side by side
    side = text.split("## Side by side (µs")[1].split("##")[0]
    assert "| N | whole step, numpy kernel | YADE engines alone | ratio (numpy / engines) |" in side
    assert "| 250 | 4.00 | 0.50 | 8.0 |" in side and "| 25000 | 3.00 | 1.00 | 3.0 |" in side


def _two_kernels():
    np_split = {"read state": 0.2, "pseudo-forces": 0.9, "write forces": 0.25}
    c_split = {"read state": 0.2, "pseudo-forces": 0.1, "write forces": 0.25}
    return [_case(250, 4.0, 0.2, kernel="numpy", split=np_split),
            _case(250, 1.4, 0.2, every2=1.1, kernel="compiled", split=c_split, compile_s=3.5),
            _case(2500, 2.4, 0.25, kernel="numpy", split=np_split),
            _case(2500, 1.3, 0.25, kernel="compiled", split=c_split, compile_s=0.2),
            _case(25000, 3.5, 0.6, kernel="numpy", split=np_split),
            _case(25000, 1.2, 0.6, kernel="compiled", split=c_split, compile_s=0.2)]


def test_kernels_side_by_side_with_peer_and_compile_time():
    after = {"machine": MACHINE, "command": "./run.sh bench --peer", "repo": "/x", "default_kernel": "compiled",
             "cases": _two_kernels(),
             "compile": {"cold": {"compile_s": 4.25, "wall_s": 9.0, "setup_s": 2.0},
                         "cached": {"compile_s": 0.31, "wall_s": 5.0, "setup_s": 1.0}},
             "peer": {"version": "1.4.2", "cases": [{"n": 250, "models": {
                 "social_force": {"us_per_agent_step": 4.2}}}, {"n": 2500, "models": {
                     "social_force": {"us_per_agent_step": 5.2}}}]}}
    text = format_performance(after)
    side = text.split("## Side by side (µs")[1].split("##")[0]
    # N | numpy | compiled | numpy / compiled | engines | ratio (compiled / engines) | JuPedSim social_force
    assert "| 250 | 4.00 | 1.40 | 2.9× | 0.20 | 7.0 | 4.20 |" in side
    assert "| 2500 | 2.40 | 1.30 | 1.8× | 0.25 | 5.2 | 5.20 |" in side
    assert "| 25000 | 3.50 | 1.20 | 2.9× | 0.60 | 2.0 |  |" in side
    # the detailed table has a kernel column; every=2 only where measured
    assert "| 250 | compiled | 1.40 | 1.26 | 0.20 | 7.0 | 1.10 |" in text
    assert "| 250 | numpy | 4.00 | 3.60 | 0.20 | 20.0 |  |" in text
    # split per kernel: read state, pseudo-forces, write forces, rest of the hook
    assert "| 250 | compiled | 0.20 | 0.10 | 0.25 | 0.65 |" in text
    assert "| 250 | numpy | 0.20 | 0.90 | 0.25 | 2.45 |" in text
    assert "cold compile_s 4.25 s, whole command 9.0 s; cached compile_s 0.31 s" in text
    assert "3.50, 0.20, 0.20 s" in text
    # the peer table compares with the default kernel
    assert "| 250 | social_force | 4.20 | 1.40 | 0.33 | 0 |" in text


def test_targets_met_missed_and_limiting_parts():
    after = {"machine": MACHINE, "command": "./run.sh bench --peer", "repo": "/x", "default_kernel": "compiled",
             "cases": _two_kernels(),
             "peer": {"version": "1.4.2", "cases": [{"n": 2500, "models": {
                 "social_force": {"us_per_agent_step": 5.2}}}]},
             "reproduction_wall_s": 200.0, "reproduction_split_s": {"table2": 20.0, "fig6_sweep": 180.0},
             "reproduction_kernel": "compiled"}
    rows = dict(targets_rows(after))
    assert TARGETS["step_us"] == {250: 1.5, 2500: 1.2} and TARGETS["engines_ratio"] == {25000: 2.5}
    assert rows["whole step ≤ 1.5 µs per evacuee-step at N = 250"] == "**met**: 1.40 µs (compiled kernel)"
    # a miss names the largest parts: rest of the hook 1.3 - 0.25 - 0.55 = 0.5, write forces 0.25, engines 0.25
    miss = rows["whole step ≤ 1.2 µs per evacuee-step at N = 2,500"]
    assert miss.startswith("**missed**: 1.30 µs (compiled kernel); limited by rest of the hook 0.50, ")
    assert "write forces 0.25" in miss and "YADE engines 0.25" in miss
    assert rows["about 3× faster than JuPedSim's social force model at N = 2,500"] == (
        "**met**: 4.0× (5.20 against 1.30 µs)")
    assert rows["N = 25,000: at most 2.5× YADE's engines alone"] == (
        "**met**: 1.20 µs against 0.60 for the engines, 2.0×")
    rep = rows["whole reproduction (Table 2 + Fig. 6 sweep) under 3 minutes on 2 cores"]
    assert rep.startswith("**missed**: 20 s + 180 s = 200 s (compiled kernel); the larger part: the Fig. 6 sweep")
    text = format_performance(after)
    assert "| whole step ≤ 1.5 µs per evacuee-step at N = 250 | **met**: 1.40 µs (compiled kernel) |" in text
    # without the default kernel (an older checkout: numpy only), the targets use what was measured
    old = {**after, "cases": [c for c in _two_kernels() if c["kernel"] == "numpy"]}
    assert dict(targets_rows(old))["whole step ≤ 1.5 µs per evacuee-step at N = 250"].startswith(
        "**missed**: 4.00 µs (numpy kernel); limited by rest of the hook 2.45, pseudo-forces 0.90")
    quick = {**after, "peer": None}
    del quick["reproduction_wall_s"]
    r = dict(targets_rows(quick))
    assert r["whole reproduction (Table 2 + Fig. 6 sweep) under 3 minutes on 2 cores"].startswith("not measured")
    assert r["about 3× faster than JuPedSim's social force model at N = 2,500"] == "not measured (`--peer`)"


def test_compile_time_failure_is_reported():
    after = {"machine": MACHINE, "command": "./run.sh bench", "repo": "/x", "cases": [_case(250, 1.4, 0.2)],
             "compile": {"error": "numba missing"}}
    assert "Compile time of the compiled kernels: not measured (numba missing)." in format_performance(after)


def test_unknown_kernel_is_refused_before_measuring(capsys):
    args = argparse.Namespace(quick=True, cases=None, kernels="numpy,fortran", from_json=None)
    assert cmd_bench(args) == 2
    assert "unknown kernel 'fortran'" in capsys.readouterr().err


def test_corridor_scene_scales_exits_signs_and_crowd():
    text = corridor_toml(30)
    assert text.count("[[exits]]") == 60 and text.count("[[signs]]") == 30
    assert "count = 2500" in text and 'x = [0.0, 280.000000]' in text


def test_peer_table_ratio_and_failures():
    after = {"machine": MACHINE, "command": "./run.sh bench --peer", "repo": "/x", "cases": [_case(250, 4.4, 0.6)],
             "peer": {"version": "1.4.2", "cases": [{"n": 250, "models": {
                 "social_force": {"us_per_agent_step": 4.0, "agents_lost": 2},
                 "collision_free_speed": {"error": "no finite timing"}}}]}}
    text = format_performance(after)
    assert "JuPedSim 1.4.2" in text
    assert "| 250 | social_force | 4.00 | 4.40 | 1.10 | 2 |" in text
    assert "| 250 | collision_free_speed | failed: no finite timing |" in text
    after["peer"] = {"version": "1.4.2", "cases": [], "error": "pip failed"}
    assert "Peer (`--peer`): not measured (pip failed)" in format_performance(after)

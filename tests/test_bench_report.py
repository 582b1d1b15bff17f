"""docs/performance.md from bench JSON (issue: performance): the table holds the measured values."""
from evac.workflows.bench import corridor_toml, format_performance


def _case(n, us, eng, every2=None):
    c = {"n": n, "us_per_evacuee_step": us, "cpu_us_per_evacuee_step": us * 0.9,
         "engine_us_per_evacuee_step": eng, "behaviour_us_per_evacuee_step": us - eng,
         "steps_per_s": 1e6 / (us * n), "setup_s": 1.5, "peak_rss_mb": 300.0,
         "split_us_per_evacuee_step": {"read state": 0.3, "pseudo-forces": 1.0}}
    if every2 is not None:
        c["us_per_evacuee_step_every2"] = every2
    return c


def test_performance_table_rows_and_ratio():
    machine = {"description": "test cpu", "load_before": [0.5, 0, 0], "load_after": [0.7, 0, 0]}
    after = {"machine": machine, "command": "./run.sh bench", "repo": "/x",
             "cases": [_case(250, 4.0, 0.5, every2=2.5), _case(25000, 3.0, 1.0),
                       {"n": 2500, "error": "MemoryError"}],
             "reproduction_wall_s": 300.0, "reproduction_split_s": {"table2": 20.0, "fig6_sweep": 280.0}}
    before = {"machine": machine, "command": "x", "repo": "/before", "cases": [_case(250, 6.0, 0.6)]}
    text = format_performance(after, before)
    assert "| 250 | 4.00 | 3.60 | 0.50 | 8.0 | 2.50 | 1000 | 1.5 | 300 |" in text
    assert "| 25000 | 3.00 | 2.70 | 1.00 | 3.0 |  | 13 |" in text     # no every=2 run at 25,000
    assert "| 2500 | failed: MemoryError |" in text
    assert "| 250 | 6.00 | 5.40 | 0.60 | 10.0 |" in text.split("## After")[0]
    assert "Table 2 (10 trials per policy) 20 s + Fig. 6 sweep (310 runs) 280 s = 300 s" in text
    # split: the parts and the rest of the hook (behaviour minus the parts)
    assert "| 250 | 0.30 | 1.00 | 2.20 |" in text


def test_corridor_scene_scales_exits_signs_and_crowd():
    text = corridor_toml(30)
    assert text.count("[[exits]]") == 60 and text.count("[[signs]]") == 30
    assert "count = 2500" in text and 'x = [0.0, 280.000000]' in text


def test_peer_table_ratio_and_failures():
    machine = {"description": "cpu", "load_before": [0.1, 0, 0], "load_after": [0.1, 0, 0]}
    after = {"machine": machine, "command": "./run.sh bench --peer", "repo": "/x", "cases": [_case(250, 4.4, 0.6)],
             "peer": {"version": "1.4.2", "cases": [{"n": 250, "models": {
                 "social_force": {"us_per_agent_step": 4.0, "agents_lost": 2},
                 "collision_free_speed": {"error": "no finite timing"}}}]}}
    text = format_performance(after)
    assert "JuPedSim 1.4.2" in text
    assert "| 250 | social_force | 4.00 | 4.40 | 1.10 | 2 |" in text
    assert "| 250 | collision_free_speed | failed: no finite timing |" in text
    after["peer"] = {"version": "1.4.2", "cases": [], "error": "pip failed"}
    assert "Peer (`--peer`): not measured (pip failed)" in format_performance(after)

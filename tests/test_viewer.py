"""The run viewer (postprocess/viewer.py, postprocess/viewer/, ./run.sh view).

Payload tests run without a browser on hand-made run directories (no YADE). Tests
marked ``browser`` open the page in headless Chromium (Debian's chromium,
chromium-driver, python3-selenium): they skip when Chromium is absent outside CI and
fail in CI (CI=true), where ./run.sh test --all installs it.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import urllib.request

import numpy as np
import pandas as pd
import pytest

from conftest import CORRIDOR, ROOT, SCENES, write_run
from evac.cli import main
from evac.model.scene import load_scene
from evac.run import rundir
from postprocess import viewer as V

EXIT3 = os.path.join(SCENES, "corridor_exit3_closes.toml")
CLOSE_T = 3.0          # exit 3 closes at 3 s (the scene's event)
DT = 0.5               # trajectory sample interval, s
N = 40                 # evacuees of the hand-made run
BLOCK = "12.0,13.0,1.0,2.0"   # a block in the main passage (avoided at 1 s, wall body at 2 s)


def hand_made_run(d, scene_path=EXIT3, n=N, seed=0, events=True):
    """A completed run of ``n`` evacuees standing still at random walkable points, the
    k-th leaving through exit 1 at t = 0.6 (k + 1) s, sampled every DT s until it leaves;
    events.csv: exit 3 closes at CLOSE_T."""
    scene = load_scene(scene_path)
    rng = np.random.default_rng(seed)
    b = scene.bounds
    pts = []
    while len(pts) < n:
        p = np.array([[rng.uniform(b.x0, b.x1), rng.uniform(b.y0, b.y1)]])
        if scene.inside(p, 0.3)[0]:
            pts.append(p[0])
    t_exit = 0.6 * (np.arange(n) + 1)
    first = scene.exit_names[0]
    rows = []
    for t in np.arange(0.0, t_exit[-1] + 1e-9, DT):
        for a in range(n):
            if t < t_exit[a]:
                rows.append({"t": round(t, 6), "agent": a, "x": pts[a][0], "y": pts[a][1],
                             "vx": 0.3, "vy": 0.4, "target": "" if t == 0 else first})
    agents = pd.DataFrame({"agent": np.arange(n), "x0": [p[0] for p in pts], "y0": [p[1] for p in pts],
                           "v0": 1.2, "exit": first, "t_exit": t_exit})
    exits = pd.DataFrame({"exit": scene.exit_names,
                          "evacuated": [n if e == first else 0 for e in scene.exit_names],
                          "completion_time": [t_exit[-1] if e == first else None for e in scene.exit_names]})
    sign = scene.signs[0].name
    signs = pd.DataFrame({"t": [0.0, 2.0], "sign": [sign, sign], "display": ["both", first],
                          "count_" + first: [0, 4]})
    meta = {"status": "completed", "scene": scene.name, "scene_path": scene_path,
            "scene_data": scene.to_dict(), "policy": "C", "threshold": None, "seed": seed,
            "model": {"radius": 0.215}, "n_evacuees": n, "evacuated": n, "t_end": float(t_exit[-1])}
    d = write_run(d, meta, agents=agents, exits=exits, signs=signs, trajectories=pd.DataFrame(rows))
    if events:
        (d / rundir.EVENTS_CSV).write_text(f"t,event,target\n1.0,avoid,\"{BLOCK}\"\n2.0,block,\"{BLOCK}\"\n"
                                           f"{CLOSE_T},close_exit,3\n")
    return d


# ------------------------------------------------------------------ payload (no browser)
@pytest.mark.parametrize("dtype", [np.int16, np.uint8, np.uint16, np.float64])
def test_pack_round_trip(dtype):
    a = (np.arange(-30, 30).reshape(6, 10) * 7).astype(dtype)
    d = V.pack(a)
    assert d["dtype"] == np.dtype(dtype).name and d["shape"] == [6, 10]
    assert np.array_equal(V.unpack(d), a)
    assert len(d["b64"]) == 4 * -(-a.nbytes // 3)        # base64: 4 characters per 3 bytes


def test_frames_quantise_positions_and_mark_absent():
    traj = pd.DataFrame({"t": [0.0, 0.0, 0.5], "agent": [7, 9, 9], "x": [1.2344, -3.0, 2.5],
                         "y": [0.5, 4.0, 4.25], "vx": [0.0, 0.3, 1.2], "vy": [0.0, 0.4, 0.5],
                         "target": ["", "b", "a"]})
    view = [-10.0, 10.0, -5.0, 5.0]
    fr = V.compute_frames(traj, [7, 9], ["a", "b"], view)
    assert list(fr["times"]) == [0.0, 0.5] and fr["x"].shape == (2, 2)
    q, cx, cy = fr["q"], fr["cx"], fr["cy"]
    assert q == 1e-3 and (cx, cy) == (0.0, 0.0)
    assert abs(cx + q * fr["x"][0, 0] - 1.2344) <= q / 2
    assert abs(cy + q * fr["y"][1, 1] - 4.25) <= q / 2
    assert fr["x"][1, 0] == V.ABSENT and fr["y"][1, 0] == V.ABSENT      # agent 7 gone at 0.5 s
    assert fr["speed"][0, 1] == round(0.5 / V.SPEED_Q) and fr["speed"][1, 1] == round(1.3 / V.SPEED_Q)
    assert list(fr["target"][0]) == [V.NO_TARGET, 1] and fr["target"][1, 1] == 0
    # a 400 m plan: coarser units, still within Int16
    assert V.quantum([0, 400, 0, 10]) * V.INT16_SPAN >= 200


def test_contact_frames_take_the_sample_at_or_before():
    c = pd.DataFrame({"t": [0.0, 0.0, 1.0], "agent": [1, 2, 2], "f_contact": [10.4, 0.0, 250.6],
                      "f_wall": 0.0, "n_contacts": 1, "overlap_max": 0.0})
    f = V.compute_contact_frames(c, [1, 2], [0.0, 0.5, 1.0, 1.5])
    assert f.tolist() == [[10, 0], [10, 0], [0, 251], [0, 251]]


def test_closed_intervals_from_events():
    ev = pd.DataFrame({"t": [3.0, 5.0, 8.0, 9.0], "event": ["close_exit", "open_exit", "close_exit", "avoid"],
                       "target": ["3", "3", "3", "1,2,3,4"]})
    got = V.compute_closed_intervals(ev, ["1", "3", "5"], closed_at_start=("5",))
    assert got == {"1": [], "3": [[3.0, 5.0], [8.0, None]], "5": [[0.0, None]]}
    assert V.compute_closed_intervals(None, ["1"]) == {"1": []}
    blocks = V.compute_block_log(pd.DataFrame({"t": [2.0, 4.0], "event": ["avoid", "block"],
                                               "target": ["1,2,3,4", "1,2,3,4"]}))
    assert blocks == [{"rect": [1.0, 2.0, 3.0, 4.0], "avoid": 2.0, "block": 4.0}]


def test_payload_of_a_run(tmp_path):
    run = hand_made_run(tmp_path / "run")
    p = V.build_payload([str(run)])
    assert len(p["runs"]) == 1 and p["geometry"]["scene"] == "corridor_exit3_closes"
    r = p["runs"][0]
    agents = pd.read_csv(run / rundir.AGENTS_CSV)
    assert r["n"] == N
    assert r["exit_times"] == sorted(round(float(t), 6) for t in agents["t_exit"])
    assert p["t_end"] == pytest.approx(agents["t_exit"].max())
    assert r["closed"]["3"] == [[CLOSE_T, None]] and r["closed"]["1"] == []
    assert r["blocks"] == [{"rect": [12.0, 13.0, 1.0, 2.0], "avoid": 1.0, "block": 2.0}]
    traj = pd.read_csv(run / rundir.TRAJECTORIES_CSV)
    assert r["times"] == sorted(traj["t"].unique().tolist())
    x = V.unpack(r["arrays"]["x"])
    assert x.shape == (len(r["times"]), N)
    assert (x != V.ABSENT).sum() == len(traj)            # one position per trajectory row
    te = V.unpack(r["arrays"]["t_exit"])
    assert np.allclose(te, agents["t_exit"])
    first = p["geometry"]["exits"][0]["name"]
    assert r["exit_log"][first] == r["exit_times"] and r["signs"][load_scene(EXIT3).signs[0].name][1] == \
        {"t": 2.0, "display": first, "counts": {first: 4}}
    assert len(p["geometry"]["exits"]) == 6 and len(p["geometry"]["walls"]) > 0


def test_page_is_self_contained(tmp_path):
    run = hand_made_run(tmp_path / "run")
    out = tmp_path / "page.html"
    assert main(["view", str(run), "--out", str(out)]) == 0
    html = out.read_text()
    assert "default-src 'none'" in html
    # nothing to fetch: no src= / href= but data: ones, no URL schemes in tags
    assert not re.search(r"""(src|href)\s*=\s*["'](?!data:)""", html)
    assert "/*__JS__*/" not in html and "__DATA__" not in html
    m = re.search(r'<script type="application/json" id="evac-data">(.*?)</script>', html, re.S)
    payload = json.loads(m.group(1))
    assert payload["runs"][0]["n"] == N
    assert main(["view", str(run)]) == 0                     # default RUN_DIR/view.html
    assert (run / "view.html").is_file()


def test_view_refuses_bad_input(tmp_path, capsys):
    run = hand_made_run(tmp_path / "run")
    (run / rundir.TRAJECTORIES_CSV).unlink()
    assert main(["view", str(run), "--out", str(tmp_path / "a.html")]) == 2
    assert "re-run with --trajectories 0.5" in capsys.readouterr().err
    assert main(["view", str(tmp_path / "nothing"), "--out", str(tmp_path / "a.html")]) == 2
    assert "run.json" in capsys.readouterr().err
    a = hand_made_run(tmp_path / "a")
    b = hand_made_run(tmp_path / "b", scene_path=os.path.join(SCENES, "crossroad.toml"), n=10)
    assert main(["view", str(a), str(b), "--out", str(tmp_path / "ab.html")]) == 2
    err = capsys.readouterr().err
    assert "must share the scene" in err and "separate ./run.sh view" in err
    assert not (tmp_path / "ab.html").exists()
    assert main(["view", str(a), "--out", str(tmp_path / "a.png")]) == 2


def test_serve_binds_this_machine_only_and_stops_on_ctrl_c(tmp_path):
    run = hand_made_run(tmp_path / "run")
    env = {**os.environ, "PYTHONPATH": f"{ROOT}:/usr/lib/python3/dist-packages", "PYTHONNOUSERSITE": "1"}
    proc = subprocess.Popen([sys.executable, "-s", "-m", "evac", "view", str(run), "--serve"], cwd=ROOT,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().startswith("wrote ")
        line = proc.stdout.readline()
        m = re.search(r"http://127\.0\.0\.1:(\d+)/", line)
        assert m and "this machine" in line, line
        body = urllib.request.urlopen(m.group(0), timeout=10).read().decode()
        assert body == (run / "view.html").read_text()
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(m.group(0) + "agents.csv", timeout=10)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and out.strip().splitlines() == ["stopped serving"]


# ------------------------------------------------------------------ in a browser
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")


@pytest.fixture(scope="module")
def browser():
    """Headless Chromium through Selenium, with the console and network logs on."""
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.options import Options
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        webdriver = None
    if webdriver is None or not CHROMIUM or not CHROMEDRIVER:
        why = ("headless Chromium is needed (Debian: chromium chromium-driver python3-selenium; "
               "./run.sh test --all installs them)")
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail("CI: " + why)
        pytest.skip(why)
    o = Options()
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              "--window-size=1400,900", "--force-device-scale-factor=1"):
        o.add_argument(a)
    o.binary_location = CHROMIUM
    o.set_capability("goog:loggingPrefs", {"browser": "ALL", "performance": "ALL"})
    d = webdriver.Chrome(service=Service(CHROMEDRIVER), options=o)
    yield d
    d.quit()


def open_page(d, path):
    d.get_log("browser")
    d.get_log("performance")                      # drop the logs of earlier pages
    d.get("file://" + str(path))
    wait_for(d, lambda: d.execute_script("return !!window.evacViewer"))


def wait_for(d, cond, timeout=10.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        v = cond()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError("condition not met in the page")


def statuses(d):
    return [e.text for e in d.find_elements("css selector", "[id^=status]")]


def console_errors(d):
    return [e for e in d.get_log("browser") if e["level"] in ("SEVERE", "ERROR")]


def slide(d, key):
    from selenium.webdriver.common.keys import Keys
    d.find_element("css selector", "input[type=range]#time").send_keys(getattr(Keys, key))


def near(rgba, hex_colour, tol=40):
    want = [int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)]
    return all(abs(a - b) <= tol for a, b in zip(rgba[:3], want))


@pytest.mark.browser
def test_page_slider_counts_and_closed_exit(browser, tmp_path):
    run = hand_made_run(tmp_path / "run")
    page = tmp_path / "page.html"
    assert main(["view", str(run), "--out", str(page)]) == 0
    d = browser
    open_page(d, page)
    assert d.find_element("css selector", "#status").text == f"t = 0.0 s · 0 of {N} out"
    probe = d.execute_script("return evacViewer.exitProbe(0, '3')")
    assert not probe["closed"] and near(probe["rgba"], probe["colour"]), probe
    slide(d, "END")
    t_end = 0.6 * N
    want = f"t = {t_end:.1f} s · {N} of {N} out"
    wait_for(d, lambda: statuses(d) == [want])
    probe = d.execute_script("return evacViewer.exitProbe(0, '3')")
    assert probe["closed"] and near(probe["rgba"], probe["closedColour"]), probe
    assert d.find_element("css selector", "canvas.floor").get_attribute("data-closed-exits") == "3"
    slide(d, "HOME")
    wait_for(d, lambda: statuses(d) == [f"t = 0.0 s · 0 of {N} out"])
    # just before and after the event
    d.execute_script(f"evacViewer.setTime({CLOSE_T - 0.1})")
    assert not d.execute_script("return evacViewer.exitProbe(0, '3')")["closed"]
    d.execute_script(f"evacViewer.setTime({CLOSE_T + 0.1})")
    p = d.execute_script("return evacViewer.exitProbe(0, '3')")
    assert p["closed"] and near(p["rgba"], p["closedColour"])
    st = d.execute_script("return evacViewer.state()")["runs"][0]
    assert st["out"] == 5 and st["inside"] == N - 5           # t_exit = 0.6, 1.2, ... 3.0 are out
    for mode in ("speed", "force", "target"):
        d.execute_script(f"evacViewer.setColour('{mode}')")
    d.execute_script("evacViewer.play(8)")
    time.sleep(0.5)
    assert d.execute_script("return evacViewer.time()") > CLOSE_T + 0.1
    assert console_errors(d) == []


@pytest.mark.browser
def test_two_runs_on_one_clock_and_no_network_request(browser, tmp_path):
    a = hand_made_run(tmp_path / "a")
    b = hand_made_run(tmp_path / "b", n=N // 2, seed=3, events=False)
    page = tmp_path / "ab.html"
    assert main(["view", str(a), str(b), "--out", str(page)]) == 0
    d = browser
    open_page(d, page)
    ids = d.execute_script("return Array.from(document.querySelectorAll('[id^=status]')).map(e => e.id)")
    assert ids == ["status", "status-2"]
    assert len(d.find_elements("css selector", ".status")) == 2
    assert statuses(d) == [f"t = 0.0 s · 0 of {N} out", f"t = 0.0 s · 0 of {N // 2} out"]
    slide(d, "END")
    wait_for(d, lambda: statuses(d) == [f"t = {0.6 * N:.1f} s · {N} of {N} out",
                                        f"t = {0.6 * N:.1f} s · {N // 2} of {N // 2} out"])
    d.execute_script("evacViewer.setLayout('overlay')")
    assert len(d.find_elements("css selector", "canvas.floor")) == 1
    d.execute_script("evacViewer.setLayout('side')")
    assert len(d.find_elements("css selector", "canvas.floor")) == 2
    # run b has no events: its exit 3 stays open on its own panel
    assert d.execute_script("return evacViewer.exitProbe(1, '3')")["closed"] is False
    assert console_errors(d) == []
    requests = []
    for e in d.get_log("performance"):
        msg = json.loads(e["message"])["message"]
        if msg["method"] == "Network.requestWillBeSent":
            requests.append(msg["params"]["request"]["url"])
    page_url = "file://" + str(page)
    assert page_url in requests                              # the log works: it saw the page
    assert [u for u in requests if u != page_url and not u.startswith("data:")] == []


@pytest.mark.browser
@pytest.mark.yade
@pytest.mark.slow
def test_corridor_run_in_the_browser(browser, tmp_path):
    """A real corridor run (./run.sh simulate scenes/corridor.toml --trajectories 0.5):
    0 of 250 out at the start, 250 of 250 at the end of the slider."""
    run = tmp_path / "corridor"
    assert main(["simulate", CORRIDOR, "--trajectories", "0.5", "--out", str(run)]) == 0
    page = tmp_path / "corridor.html"
    assert main(["view", str(run), "--out", str(page)]) == 0
    d = browser
    open_page(d, page)
    slide(d, "END")
    wait_for(d, lambda: statuses(d)[0].endswith("250 of 250 out"))
    slide(d, "HOME")
    wait_for(d, lambda: statuses(d) == ["t = 0.0 s · 0 of 250 out"])
    assert console_errors(d) == []


def test_view_hint_names_runs_or_how_to_record_one(tmp_path):
    from evac.model.params import RunParams
    from evac.workflows.trials import Job
    from evac.workflows.view_cmd import view_hint
    a, b = hand_made_run(tmp_path / "A_seed01"), hand_made_run(tmp_path / "B_seed01")
    jobs = [Job("a", EXIT3, RunParams(policy="A", seed=1), str(a)),
            Job("b", EXIT3, RunParams(policy="B", seed=1), str(b))]
    assert view_hint(jobs) == f"view them in the browser: ./run.sh view {a} {b}"
    for d in (a, b):
        (d / rundir.TRAJECTORIES_CSV).unlink()
    hint = view_hint(jobs)
    assert f"./run.sh simulate {EXIT3} --policy A --seed 1 --trajectories 0.5 --out runs/view/A_seed01" in hint
    assert hint.endswith("&& ./run.sh view runs/view/A_seed01")
    assert view_hint([Job("c", EXIT3, RunParams(), str(tmp_path / "none"))]) is None

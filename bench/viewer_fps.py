"""Frame rate of the run viewer's page (./run.sh view) in headless Chromium, and its size.

Opens FILE.html headless (Debian's chromium, chromium-driver, python3-selenium), plays it
for ``seconds`` of wall time at ``speed`` times real time (in each colour mode given),
and counts the frames the page drew (window.evacViewer.stats.renders: one per
requestAnimationFrame in which the time moved) and the requestAnimationFrame callbacks,
and the time of one drawing (render_ms); on a loaded machine, the CPU time the
browser's processes (all of them: page, compositor, GPU) spent per frame shown
(cpu_ms_per_frame; 1000 / it is the frame rate the same CPU would give unshared);
fps = frames / wall seconds. Also a screenshot (``--png``) at ``--shot-t`` s.

    PYTHONPATH=. /usr/bin/python3 -s bench/viewer_fps.py runs/concourse_B.html [--seconds 5] [--speed 4]
        [--modes target,speed,force] [--json FILE] [--png FILE --shot-t 30]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import time


def driver(width: int, height: int):
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service
    o = Options()
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              f"--window-size={width},{height}", "--force-device-scale-factor=1"):
        o.add_argument(a)
    o.binary_location = shutil.which("chromium")
    o.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=o)


def tree_cpu_s(root: int) -> float:
    """CPU seconds (user + system) of process ``root`` and all its descendants (/proc)."""
    parent, cpu = {}, {}
    tick = os.sysconf("SC_CLK_TCK")
    for p in os.listdir("/proc"):
        if not p.isdigit():
            continue
        try:
            with open(f"/proc/{p}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parent[int(p)] = int(fields[1])
        cpu[int(p)] = (int(fields[11]) + int(fields[12])) / tick
    total = 0.0
    for pid in cpu:
        q = pid
        while q > 1 and q != root:
            q = parent.get(q, 0)
        if q == root:
            total += cpu[pid]
    return total


def measure(d, seconds: float, speed: float, mode: str) -> dict:
    d.execute_script(f"evacViewer.pause(); evacViewer.setColour('{mode}'); evacViewer.setTime(0);")
    time.sleep(0.3)
    root = d.service.process.pid
    c0 = tree_cpu_s(root)
    r0 = d.execute_script("return [evacViewer.stats.renders, evacViewer.stats.ticks, performance.now()]")
    d.execute_script(f"evacViewer.play({speed})")
    time.sleep(seconds)
    r1 = d.execute_script("return [evacViewer.stats.renders, evacViewer.stats.ticks, performance.now(), "
                          "evacViewer.time(), evacViewer.playing()]")
    cpu = tree_cpu_s(root) - c0
    d.execute_script("evacViewer.pause()")
    wall = (r1[2] - r0[2]) / 1000
    return {"mode": mode, "wall_s": round(wall, 2), "frames": r1[0] - r0[0], "raf_ticks": r1[1] - r0[1],
            "fps": round((r1[0] - r0[0]) / wall, 1), "raf_per_s": round((r1[1] - r0[1]) / wall, 1),
            "sim_t_reached_s": round(r1[3], 2), "still_playing": bool(r1[4]),
            "browser_cpu_s": round(cpu, 2),
            "cpu_ms_per_frame": round(1000 * cpu / max(1, r1[0] - r0[0]), 2)}


def render_ms(d, mode: str, n: int = 40) -> float:
    """Mean wall time of one drawing of the page (synchronous, n times spread over the run;
    a pixel read at the end flushes the canvas), ms."""
    return round(d.execute_script(f"""
        evacViewer.setColour('{mode}');
        var T = evacViewer.tEnd, c = document.querySelector('canvas.floor').getContext('2d');
        var t0 = performance.now();
        for (var i = 0; i < {n}; i++) {{ evacViewer.setTime(T * (0.05 + 0.5 * i / {n})); c.getImageData(0, 0, 1, 1); }}
        return (performance.now() - t0) / {n};"""), 2)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("page")
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--speed", type=float, default=4.0, help="times real time (4: 20 s of the run in 5 s)")
    ap.add_argument("--modes", default="target,speed,force")
    ap.add_argument("--width", type=int, default=1400)
    ap.add_argument("--height", type=int, default=900)
    ap.add_argument("--json", default=None)
    ap.add_argument("--png", default=None)
    ap.add_argument("--shot-t", type=float, default=30.0)
    args = ap.parse_args()
    page = os.path.abspath(args.page)
    d = driver(args.width, args.height)
    try:
        t0 = time.perf_counter()
        d.get("file://" + page)
        while not d.execute_script("return !!window.evacViewer"):
            time.sleep(0.05)
        load_s = time.perf_counter() - t0
        out = {"page": args.page, "bytes": os.path.getsize(page), "load_s": round(load_s, 2),
               "n_runs": d.execute_script("return evacViewer.state().runs.length"),
               "n_evacuees": [r["n"] for r in d.execute_script("return evacViewer.state().runs")],
               "window": [args.width, args.height], "speed": args.speed,
               "browser": d.capabilities.get("browserVersion"),
               "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
               f"load average {os.getloadavg()[0]:.1f}", "runs": []}
        for mode in [m for m in args.modes.split(",") if m]:
            row = measure(d, args.seconds, args.speed, mode)
            row["render_ms"] = render_ms(d, mode)
            out["runs"].append(row)
        errors = [e for e in d.get_log("browser") if e["level"] == "SEVERE"]
        out["console_errors"] = len(errors)
        if args.png:
            d.execute_script(f"evacViewer.setColour('target'); evacViewer.setTime({args.shot_t})")
            time.sleep(0.3)
            d.save_screenshot(args.png)
    finally:
        d.quit()
    text = json.dumps(out, indent=1)
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

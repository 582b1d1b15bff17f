"""Exit bound against network bound (docs/model.md §13) per scenario, from the start state
of each compare seed: ``./run.sh`` python bench/network_bound_scenarios.py [seeds] [scene ...].
Prints one row per scene: exit bound, network bound (mean over seeds, min-max), graph
size and the network bound's time (build + solves)."""
from __future__ import annotations

import sys
import time

import numpy as np

from evac.model.behaviour import nav_cache_dir, nav_floor, nav_needs
from evac.model.bound import completion_bound
from evac.model.navigation import build_navigation
from evac.model.network_bound import network_bound
from evac.model.population import assigned_exits, place_evacuees
from evac.model.scene import load_scene

SCENES = ["scenes/scenarios/corridor.toml", "scenes/scenarios/corridor_exit3_closes.toml",
          "scenes/scenarios/corridor_left_crowd.toml", "scenes/scenarios/corridor_unequal_widths.toml",
          "scenes/scenarios/long_hall.toml", "scenes/scenarios/large_layout.toml"]


def main(argv):
    seeds = int(argv[0]) if argv else 20
    scenes = argv[1:] or SCENES
    print("scene,seeds,exit_bound,network_bound,network_min,network_max,cells,interfaces,nodes,arcs,"
          "solves,network_s_mean,network_s_max")
    for path in scenes:
        sc = load_scene(path)
        m = sc.model
        nav = build_navigation(sc.passages, sc.exits, clearance=m.radius, spacing=m.nav_spacing,
                               cache_dir=nav_cache_dir(), reach=m.nav_reach, needs=nav_needs(sc),
                               floor=nav_floor(sc))
        fixed = assigned_exits(sc) if sc.groups else None
        if fixed is not None and not (fixed >= 0).any():
            fixed = None
        eb, nb, secs, last = [], [], [], None
        for seed in range(1, seeds + 1):
            xy, v0 = place_evacuees(sc, seed)
            b = completion_bound(sc, xy, v0, nav, fixed=fixed)
            t = time.perf_counter()
            r = network_bound(sc, xy, v0, hint=b.completion_s)
            secs.append(time.perf_counter() - t)
            eb.append(b.completion_s)
            nb.append(r.completion_s)
            last = r
        print(f"{sc.name},{seeds},{np.mean(eb):.3f},{np.mean(nb):.3f},{min(nb):.3f},{max(nb):.3f},"
              f"{last.cells},{last.interfaces},{last.nodes},{last.arcs},{last.solves},"
              f"{np.mean(secs):.2f},{max(secs):.2f}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])

"""Write yade_scripts/threshold_sweep.table: the paper's Fig. 6 sweep (Horii et al. §3.3).

31 conditions x 10 seeds = 310 lines: policy A (static sign) and policy B with sign
threshold T = 1..30 on the crossroad scene, the same seeds 1..10 for every condition.

    /usr/bin/python3 yade_scripts/make_tables.py        # rewrites the table

Variants: the same sweep with another sign count rule (not committed; docs/sweep.md),
e.g. ``--count route --out runs/threshold_sweep_route.table``, or under another movement
preset (docs/model.md §17; the table column ``preset``), committed for the calibrated one:

    /usr/bin/python3 yade_scripts/make_tables.py --preset calibrated \
        --out yade_scripts/threshold_sweep_calibrated.table
"""
import argparse
import os

HERE = os.path.dirname(os.path.abspath(__file__))
SEEDS = range(1, 11)
THRESHOLDS = range(1, 31)
SCENE = "'scenes/crossroad.toml'"

HEADER = """\
# The paper's Fig. 6 (Horii et al. section 3.3; docs/model.md §8): completion time against the
# sign threshold T. Crossroad scene, 75 evacuees; policy A (static sign, threshold inf)
# and policy B (adaptive sign) with T = 1..30; 10 trials per condition with the same
# seeds 1..10 for every condition: 31 x 10 = 310 lines. Written by yade_scripts/make_tables.py.
#
# Run it (about 5 min on 2 cores), then make the figure:
#   ./run.sh sweep yade_scripts/threshold_sweep.table --jobs 2 --out runs/threshold_sweep
#   ./run.sh fig6 runs/threshold_sweep
# or with plain yade-batch, from the repository root (the wrapper imports YADE as a
# module, so no job opens a network console; unshare -n keeps yade-batch's own status
# page off the network; the log folder must exist or yade-batch hangs):
#   mkdir -p runs/threshold_sweep/logs && EVAC_SWEEP_DIR=runs/threshold_sweep unshare -n \\
#     yade-batch --jobs 2 --log runs/threshold_sweep/logs/%.log \\
#     --executable yade_scripts/evac-python yade_scripts/threshold_sweep.table yade_scripts/evacuate.py
#
# Format (docs/sweep.md): whitespace-separated columns, headings on the first non-comment
# line; description names the run directory. Every value is eval()'d by YADE (strings need
# quotes; inf is math.inf): a table is code, run only tables you trust.
"""


def rows(count=None, preset=None):
    extra = ((f"'{count}'",) if count else ()) + ((f"'{preset}'",) if preset else ())
    for s in SEEDS:
        yield (f"A_s{s:02d}", SCENE, "'A'", "inf", str(s)) + extra
    for t in THRESHOLDS:
        for s in SEEDS:
            yield (f"B_T{t:02d}_s{s:02d}", SCENE, "'B'", str(t), str(s)) + extra


def table_text(count=None, preset=None) -> str:
    head = (("description", "scene", "policy", "threshold", "seed") + (("count",) if count else ())
            + (("preset",) if preset else ()))
    body = [head] + list(rows(count, preset))
    widths = [max(len(r[k]) for r in body) for k in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in body]
    header = HEADER
    if count:
        header = (f"# VARIANT: sign count rule count = '{count}' (docs/model.md §7) instead of the default.\n"
                  + HEADER.replace("threshold_sweep", f"threshold_sweep_{count}"))
    if preset:
        header = (f"# VARIANT: movement preset '{preset}' (evac/model/presets/{preset}.toml, docs/model.md §17)"
                  " instead of the paper's.\n"
                  + header.replace("threshold_sweep", f"threshold_sweep_{preset}")
                  .replace("make_tables.py.", f"make_tables.py --preset {preset}."))
    return header + "\n".join(lines) + "\n"


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", default=None, help="sign count rule column (in_arm, route, assigned)")
    ap.add_argument("--preset", default=None, help="movement preset column (e.g. calibrated)")
    ap.add_argument("--out", default=os.path.join(HERE, "threshold_sweep.table"), help="table to write")
    a = ap.parse_args()
    with open(a.out, "w") as f:
        f.write(table_text(a.count, a.preset))
    print(f"wrote {a.out}: {sum(1 for _ in rows(a.count, a.preset))} lines")

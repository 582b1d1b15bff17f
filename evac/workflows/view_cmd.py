"""``./run.sh view RUN_DIR [RUN_DIR ...] [--out FILE.html] [--serve]``: the run viewer.

One self-contained HTML page (no network: everything inlined; postprocess/viewer.py and
postprocess/viewer/) replaying the runs on one clock: floor plan, exits open or closed,
blocks, evacuees to scale, signs, crowd fields, evacuees out against time. Runs must
be of one scene and have trajectories.csv (``simulate ... --trajectories 0.5``).
``--serve`` serves the page on 127.0.0.1 only (this machine), on a free port.
"""
from __future__ import annotations

import http.server
import os
import sys

from ..run import rundir

VIEW_HTML = "view.html"               # default page of one run: RUN_DIR/view.html
VIEW_RUNS_HTML = "view_runs.html"     # default page of several runs: in the first RUN_DIR
SIZE_WARN_BYTES = 25 * 1024 * 1024


def default_out(run_dirs) -> str:
    """RUN_DIR/view.html for one run, FIRST_RUN_DIR/view_runs.html for several."""
    return os.path.join(str(run_dirs[0]), VIEW_HTML if len(run_dirs) == 1 else VIEW_RUNS_HTML)


def view_hint(jobs) -> str | None:
    """The one line ``./run.sh`` (table2) and ``compare`` print at the end: the command to
    view runs of theirs (trials.Job's of one scene and seed, e.g. policies A and B) in the
    browser; where they were run without trajectories, the command that records one."""
    done = [j for j in jobs if rundir.is_complete(j.out_dir)]
    if not done:
        return None
    with_traj = [j.out_dir for j in done if os.path.isfile(os.path.join(j.out_dir, rundir.TRAJECTORIES_CSV))]
    if with_traj:
        return "view them in the browser: ./run.sh view " + " ".join(with_traj[:2])
    j = done[0]
    out = os.path.join("runs", "view", os.path.basename(os.path.normpath(j.out_dir)))
    return (f"view one in the browser (these runs have no trajectories): ./run.sh simulate {j.scene_path} "
            f"--policy {j.run.policy} --seed {j.run.seed} --trajectories 0.5 --out {out} && ./run.sh view {out}")


def page_server(path: str, host: str = "127.0.0.1", port: int = 0):
    """An HTTP server on ``host`` (this machine only) and a free port serving the one
    file ``path`` at / and /<its name> (404 for anything else)."""
    body = open(path, "rb").read()
    name = "/" + os.path.basename(path)

    class Page(http.server.BaseHTTPRequestHandler):
        def do_GET(self):   # noqa: N802 (the http.server name)
            if self.path.split("?")[0] not in ("/", name):
                self.send_error(404, "only the viewer page is served here")
                return
            self.send_response(200)
            self.send_header("Content-Type", "text/html; charset=utf-8")
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):   # quiet: the command prints its own lines
            pass

    return http.server.ThreadingHTTPServer((host, port), Page)


def cmd_view(args) -> int:
    from postprocess.viewer import ViewError, write_view
    out = args.out or default_out(args.run_dirs)
    if not out.lower().endswith((".html", ".htm")):
        print(f"error: --out {out}: the page is HTML. Fix: end the name in .html", file=sys.stderr)
        return 2
    try:
        path = write_view(args.run_dirs, out)
    except (ViewError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    size = os.path.getsize(path)
    print(f"wrote {path} ({size / 1e6:.1f} MB, {len(args.run_dirs)} run(s); self-contained, "
          f"open it in a browser)")
    if size > SIZE_WARN_BYTES:
        print("note: over 25 MB; record trajectories less often (--trajectories 1) for a smaller page",
              file=sys.stderr)
    if not args.serve:
        return 0
    server = page_server(path)
    host, port = server.server_address[:2]
    print(f"serving http://{host}:{port}/ on {host} only (this machine, not the network); "
          "Ctrl-C to stop", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        print("\nstopped serving", flush=True)
        return 130
    finally:
        server.server_close()
    return 0


def register(sub) -> None:
    p = sub.add_parser("view", help="the run viewer: one self-contained HTML page replaying runs "
                                    "(floor plan, evacuees, signs, exits, crowd fields) on one clock")
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR",
                   help="run directories of one scene, with trajectories.csv (simulate --trajectories 0.5)")
    p.add_argument("--out", default=None, metavar="FILE.html",
                   help=f"page to write (default RUN_DIR/{VIEW_HTML}; several runs: "
                        f"FIRST_RUN_DIR/{VIEW_RUNS_HTML})")
    p.add_argument("--serve", action="store_true",
                   help="also serve the page on 127.0.0.1 (this machine only) on a free port until Ctrl-C")
    p.set_defaults(func=cmd_view)

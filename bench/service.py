"""The service end to end: `rivetplan serve` on a free loopback port, real HTTP.

1. Latency: POST 10-, 100- and 500-hole patterns (the flat example panel's frame and extent,
   holes on a regular grid; OCP timing unless --timing), p50 / p95 of the time until the plan
   is done (a plan above the background threshold answers 202: the time runs until its GET
   says done), the planner's own solve time and what the service adds (the difference), and
   the download sizes of the 100-hole plan in every format, plain and gzip.
2. Load: 8 concurrent clients for 30 s on a mix of reads, suitability checks, small plans and
   downloads; throughput, refusals by design (429 busy: more streaming downloads or plans
   than the service's limits allow; a client retries after its Retry-After) and errors (any
   other non-2xx, any transport error).

Usage: python bench/service.py [--repeats 5] [--clients 8] [--seconds 30] [--timing ocp]
Loopback only; every loop is bounded.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

from dynamics.robot import paper_robot
from planner.motion import OcpBackend

ROOT = Path(__file__).resolve().parents[1]
FLAT = json.loads((ROOT / "examples" / "flat_panel.json").read_text())


def grid_pattern(n: int, timing: str) -> dict:
    """n holes on a regular grid over the flat example panel (its frame, its extent)."""
    pos = np.array([h["position"] for h in FLAT["holes"]])
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    cols = int(np.ceil(np.sqrt(n * (hi[1] - lo[1]) / (hi[0] - lo[0]))))
    rows = int(np.ceil(n / cols))
    xs, ys = np.linspace(lo[0], hi[0], rows), np.linspace(lo[1], hi[1], cols)
    holes = [{"id": f"h{k}", "position": [float(x), float(y), 0.0], "normal": [0.0, 0.0, 1.0]}
             for k, (x, y) in enumerate((x, y) for x in xs for y in ys)][:n]
    return {"holes": holes, "frame": FLAT["frame"], "options": {"timing": timing}}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(data_dir: str, workers: int) -> tuple[subprocess.Popen, str]:
    """The server, its log in data_dir/server.log."""
    port = free_port()
    env = {**os.environ, "RIVETPLAN_DATA_DIR": data_dir, "RIVETPLAN_LOG_LEVEL": "warning"}
    env.pop("RIVETPLAN_DATABASE_URL", None)
    env.pop("RIVETPLAN_API_KEY", None)
    log = open(Path(data_dir) / "server.log", "wb")  # noqa: SIM115 -- lives with the server
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--host", "127.0.0.1",
                             "--port", str(port), "--workers", str(workers)], env=env,
                            cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    end = time.monotonic() + 60
    while time.monotonic() < end:
        try:
            if httpx.get(f"{url}/readyz", timeout=1).status_code == 200:
                return proc, url
        except httpx.TransportError:
            pass
        time.sleep(0.1)
    proc.kill()
    raise SystemExit("the server did not become ready in 60 s")


def plan_until_done(client: httpx.Client, body: dict, limit_s: float = 300.0) -> tuple[float, dict]:
    """(seconds until done, the Plan)."""
    t0 = time.perf_counter()
    r = client.post("/v1/plans", json=body)
    if r.status_code not in (201, 202):
        raise RuntimeError(f"POST /v1/plans: {r.status_code} {r.text[:300]}")
    plan = r.json()
    end = time.monotonic() + limit_s
    while plan["status"] == "running" and time.monotonic() < end:
        time.sleep(0.05)
        plan = client.get(r.headers["location"]).json()
    if plan["status"] != "done":
        raise RuntimeError(f"plan {plan['id']} {plan['status']}: {plan['error']}")
    return time.perf_counter() - t0, plan


def pct(values: list[float], p: float) -> float:
    return float(np.percentile(values, p)) if values else float("nan")


def latency(url: str, repeats: int, timing: str) -> str:
    """p50/p95 per size; returns the id of a 100-hole plan for the downloads."""
    plan_100 = ""
    with httpx.Client(base_url=url, timeout=600) as c:
        plan_until_done(c, grid_pattern(10, timing))  # warm-up: solver set-up, imports
        print(f"{'holes':>6} {'runs':>5} {'p50 [s]':>9} {'p95 [s]':>9} {'planned':>8} "
              f"{'cycle [s]':>10} {'solve p50 [s]':>14} {'service p50 [s]':>16}")
        for n, runs in ((10, repeats), (100, repeats), (500, max(1, repeats // 3))):
            times, solves, plan = [], [], {}
            for _ in range(runs):
                seconds, plan = plan_until_done(c, grid_pattern(n, timing))
                times.append(seconds)
                solves.append(plan["summary"]["solve_time_s"])
            s = plan["summary"]
            service = [t - v for t, v in zip(times, solves, strict=True)]
            print(f"{n:>6} {runs:>5} {pct(times, 50):>9.3f} {pct(times, 95):>9.3f} "
                  f"{s['n_planned']:>8} {s['cycle_time_s']:>10.1f} {pct(solves, 50):>14.3f} "
                  f"{pct(service, 50):>16.3f}")
            if n == 100:
                plan_100 = plan["id"]
    return plan_100


def downloads(url: str, plan_id: str) -> None:
    print(f"\ndownloads of the 100-hole plan at 250 Hz ({'format':s}: plain / gzip, time):")
    with httpx.Client(base_url=url, timeout=600) as c:
        for fmt in ("json", "csv", "joint_trajectory"):
            sizes = []
            t0 = time.perf_counter()
            for enc in ("identity", "gzip"):
                with c.stream("GET", f"/v1/plans/{plan_id}/trajectory",
                              params={"format": fmt, "rate_hz": 250},
                              headers={"accept-encoding": enc}) as r:
                    r.raise_for_status()
                    sizes.append(sum(len(b) for b in r.iter_raw()))
            print(f"  {fmt:<17} {sizes[0] / 1e6:8.2f} MB / {sizes[1] / 1e6:6.2f} MB  "
                  f"({(time.perf_counter() - t0) / 2:.2f} s each)")


def load(url: str, clients: int, seconds: float, plan_id: str, timing: str) -> None:
    """`clients` threads, each its own connection, on a weighted mix until the clock ends."""
    small = grid_pattern(10, timing)
    check = {k: small[k] for k in ("holes", "frame")}
    mix = [("GET", f"/v1/plans/{plan_id}", None)] * 4 + [("GET", "/v1/robot", None)] * 2 + [
        ("POST", "/v1/suitability", check)] * 2 + [("POST", "/v1/plans", small)] + [
        ("GET", f"/v1/plans/{plan_id}/trajectory?format=csv&rate_hz=10", None)]
    counts = {"ok": 0, "busy": 0, "errors": 0}
    by_kind: dict[str, list[float]] = {}
    errors: list[str] = []
    busy: list[str] = []  # the first refusal, as an example
    lock = threading.Lock()
    end = time.monotonic() + seconds

    def worker(seed: int) -> None:
        rng = random.Random(seed)
        with httpx.Client(base_url=url, timeout=120) as c:
            while time.monotonic() < end:
                method, path, body = rng.choice(mix)
                t0 = time.perf_counter()
                try:
                    r = c.request(method, path, json=body)
                    kind = ("ok" if 200 <= r.status_code < 300 else
                            "busy" if r.status_code == 429 else "errors")
                    why = f"{method} {path}: {r.status_code} {r.text[:200]}"
                except httpx.HTTPError as exc:
                    kind, why = "errors", f"{method} {path}: {exc!r}"
                dt = time.perf_counter() - t0
                with lock:
                    counts[kind] += 1
                    by_kind.setdefault(f"{method} {path.split('?')[0]}", []).append(dt)
                    if kind == "errors" and len(errors) < 5:
                        errors.append(why)
                    elif kind == "busy" and not busy:
                        busy.append(why)

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(clients)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    total = sum(counts.values())
    print(f"\nload: {clients} clients for {wall:.1f} s: {total} requests, "
          f"{total / wall:.1f} req/s, {counts['busy']} refused busy (429, by design), "
          f"{counts['errors']} errors")
    for kind, ts in sorted(by_kind.items()):
        print(f"  {kind:<48} n={len(ts):>5}  p50 {pct(ts, 50) * 1e3:8.1f} ms  "
              f"p95 {pct(ts, 95) * 1e3:8.1f} ms")
    for why in busy:
        print(f"  refused, e.g.: {why}")
    for why in errors:
        print(f"  error: {why}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="runs per size (500 holes: / 3)")
    ap.add_argument("--clients", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--workers", type=int, default=1, help="uvicorn workers")
    ap.add_argument("--timing", default="ocp", choices=("ocp", "ruckig", "toppra"))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="rivetplan-bench-") as data_dir:
        proc, url = start_server(data_dir, args.workers)
        try:
            print(f"server {url}, {os.cpu_count()} CPUs, timing {args.timing}")
            print(OcpBackend().compiled_summary(paper_robot()) + "\n")  # the server's own dir
            plan_id = latency(url, args.repeats, args.timing)
            downloads(url, plan_id)
            load(url, args.clients, args.seconds, plan_id, args.timing)
        except Exception:
            tail = (Path(data_dir) / "server.log").read_text(errors="replace")[-3000:]
            print(f"server log (tail):\n{tail}", file=sys.stderr)
            raise
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()


if __name__ == "__main__":
    main()

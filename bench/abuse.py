"""Abuse: the real server, every attack of issue 14 and variants, watched for memory and health.

Starts `rivetplan serve` on a free loopback port in its own session (so the server, its fork
server and its worker processes are one group), then for each case: sends it, and reports
its status and error code, the group's peak RSS while it ran, the time to the answer (to the
first byte for a download), and the time until the next small plan succeeds. A watchdog
thread sums the group's RSS every 20 ms and SIGKILLs the whole group past --rss-limit-mb, so
a regression is a failed case, not a machine out of memory. Then the worst of each column,
and a load of --clients clients POSTing small plans for --seconds while /healthz and /readyz
are timed (p50, p99, max).

Usage: python bench/abuse.py [--clients 100] [--seconds 60] [--rss-limit-mb 2048]
       [--cases NAME,...] [--no-load]
Loopback only; every loop and request is bounded in count and time.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
HOLE = {"id": "a", "position": [0.5, 0.0, 0.3]}
PAGE = os.sysconf("SC_PAGE_SIZE")


def grid_holes(n: int) -> list[dict]:
    """n reachable holes (every one suitable or marginal) on a 12 x 12 grid at z = 0.3 m."""
    xs, ys = np.linspace(0.45, 0.75, 12), np.linspace(-0.25, 0.25, 12)
    pts = [(x, y) for x in xs for y in ys]
    return [{"id": f"g{i}", "position": [float(x), float(y), 0.3]}
            for i, (x, y) in enumerate(pts[k % len(pts)] for k in range(n))]


def big_pattern(n: int = 5000) -> dict:
    """n holes on a square grid over the same area (a 5000-hole panel: 71 x 71 at 4-7 mm)."""
    side = int(np.ceil(np.sqrt(n)))
    xs, ys = np.linspace(0.45, 0.75, side), np.linspace(-0.25, 0.25, side)
    holes = [{"id": f"b{i}", "position": [float(x), float(y), 0.3]}
             for i, (x, y) in enumerate((x, y) for x in xs for y in ys)][:n]
    return {"holes": holes, "options": {"timing": "ruckig", "wait": False}}


def small_plan(n: int = 3, timing: str = "ruckig") -> dict:
    return {"holes": grid_holes(n), "options": {"timing": timing, "time_limit_s": 10}}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def session_rss(sid: int) -> tuple[int, int]:
    """(bytes of RSS, number of processes) of every process in session `sid`."""
    total, count = 0, 0
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/stat", "rb") as fh:
                fields = fh.read().rsplit(b")", 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == sid:  # field 6 of stat: the session id
            total += int(fields[21]) * PAGE  # field 24: rss in pages
            count += 1
    return total, count


class Watchdog(threading.Thread):
    """Samples a session's RSS; past `limit` bytes it SIGKILLs the session's process group."""

    def __init__(self, sid: int, limit: int, every_s: float = 0.02) -> None:
        super().__init__(daemon=True, name="rss-watchdog")
        self.sid, self.limit, self.every_s = sid, limit, every_s
        self.peak = 0
        self.window_peak = 0
        self.fired = False
        self._stop = threading.Event()

    def run(self) -> None:
        while not self._stop.is_set():
            rss, count = session_rss(self.sid)
            self.peak = max(self.peak, rss)
            self.window_peak = max(self.window_peak, rss)
            if rss > self.limit and not self.fired:
                self.fired = True
                try:
                    os.killpg(self.sid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            if count == 0:
                return
            time.sleep(self.every_s)

    def reset_window(self) -> None:
        self.window_peak = session_rss(self.sid)[0]

    def stop(self) -> None:
        self._stop.set()


class ServerGroup:
    """`rivetplan serve` in its own session on 127.0.0.1, with a data dir and a watchdog."""

    def __init__(self, data_dir: Path, env: dict[str, str] | None = None,
                 rss_limit: int = 2 << 30) -> None:
        self.data_dir = Path(data_dir)
        self.env = {**os.environ, "RIVETPLAN_DATA_DIR": str(self.data_dir),
                    "RIVETPLAN_LOG_LEVEL": "warning", **(env or {})}
        for k in ("RIVETPLAN_DATABASE_URL", "RIVETPLAN_API_KEY"):
            if k not in (env or {}):
                self.env.pop(k, None)
        self.rss_limit = rss_limit
        self.proc: subprocess.Popen | None = None
        self.watchdog: Watchdog | None = None
        self.port = 0

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, timeout_s: float = 90.0) -> None:
        self.port = free_port()
        log = open(self.data_dir / "server.log", "ab")  # noqa: SIM115 -- lives with the server
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--host", "127.0.0.1", "--port",
             str(self.port)], env=self.env, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True)
        self.watchdog = Watchdog(self.proc.pid, self.rss_limit)
        self.watchdog.start()
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise RuntimeError(f"the server exited: {self.log_tail()}")
            try:
                if httpx.get(f"{self.url}/readyz", timeout=1).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.1)
        self.kill()
        raise RuntimeError(f"the server was not ready in {timeout_s:g} s: {self.log_tail()}")

    def log_tail(self, n: int = 3000) -> str:
        try:
            return (self.data_dir / "server.log").read_text(errors="replace")[-n:]
        except OSError:
            return ""

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def kill(self) -> None:
        """SIGKILL the whole group (server, fork server, workers)."""
        if self.proc is None:
            return
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(timeout=10)

    def stop(self) -> None:
        if self.alive():
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                pass
        self.kill()
        if self.watchdog is not None:
            self.watchdog.stop()


@dataclass
class Case:
    name: str
    method: str
    path: str
    body: dict | str | None = None
    params: dict = field(default_factory=dict)
    setup: str | None = None  # "long_plan" / "big_plan": path gets {id} of a plan made first
    stream_s: float = 0.0  # a download: read this long, then hang up
    expect: tuple[int, ...] = (413, 422)


def _surrogate_body() -> str:
    return '{"holes":[{"id":"\\ud800","position":[0.5,0,0.3]}]}'


def cases() -> list[Case]:
    """Every case of issue 14's "Why", then variants."""
    gun = {"frequency_hz": 0.1, "blows": 10000}
    two = [HOLE, {"id": "b", "position": [0.6, 0.1, 0.3]}]
    return [
        Case("suitability gun 0.1 Hz x 10000 blows", "POST", "/v1/suitability",
             {"holes": [HOLE], "gun": gun}),
        Case("plan gun 0.1 Hz x 10000 blows", "POST", "/v1/plans", {"holes": [HOLE], "gun": gun}),
        Case("plan gun 0.5 Hz x 10000 blows", "POST", "/v1/plans",
             {"holes": [HOLE], "gun": {"frequency_hz": 0.5, "blows": 10000}}),
        Case("pose gun 0.5 Hz x 10000 blows", "POST", "/v1/analysis/pose",
             {"q": [0, -0.785, 1.571], "gun": {"frequency_hz": 0.5, "blows": 10000}}),
        Case("plan 5000 holes x 1000 blows at 5 Hz", "POST", "/v1/plans",
             {"holes": [{"id": f"h{i}", "position": [0.5, 0.0, 0.3]} for i in range(5000)],
              "gun": {"frequency_hz": 5.0, "blows": 1000}}),
        Case("toppra velocity 1e-6", "POST", "/v1/plans",
             {"holes": two, "limits": {"velocity": [1e-6] * 3}, "options": {"timing": "toppra"}}),
        Case("ocp velocity 1e-6", "POST", "/v1/plans",
             {"holes": two, "limits": {"velocity": [1e-6] * 3}}),
        Case("ruckig acceleration 1e-9", "POST", "/v1/plans",
             {"holes": two, "limits": {"acceleration": [1e-9] * 3},
              "options": {"timing": "ruckig"}}),
        Case("ocp velocity 0.05", "POST", "/v1/plans",
             {**small_plan(4, "ocp"), "limits": {"velocity": [0.05] * 3}},
             expect=(201, 413, 422, 503)),
        Case("limits 1e308", "POST", "/v1/plans",
             {"holes": two, "limits": {k: [1e308] * 3 for k in
                                       ("velocity", "acceleration", "jerk", "torque")},
              "options": {"timing": "ruckig"}}),
        Case("ruckig jerk 1e-6", "POST", "/v1/plans",
             {"holes": two, "limits": {"jerk": [1e-6] * 3}, "options": {"timing": "ruckig"}}),
        Case("toppra jerk 1e-6", "POST", "/v1/plans",
             {"holes": two, "limits": {"jerk": [1e-6] * 3}, "options": {"timing": "toppra"}}),
        Case("lone surrogate id", "POST", "/v1/plans", _surrogate_body()),
        Case("offset 2^63", "GET", "/v1/plans", params={"offset": 2**63}),
        Case("offset 2^31", "GET", "/v1/plans", params={"offset": 2**31}),
        Case("settle tolerance 1e-300", "POST", "/v1/plans",
             {**small_plan(2), "options": {"settle_tolerance_m": 1e-300}}),
        Case("damping 1e-12 (settles after hours)", "POST", "/v1/plans",
             {**small_plan(2), "gun": {"damping_ratio": 1e-12}},
             expect=(201, 413, 422)),
        Case("pulse width 1e-9", "POST", "/v1/plans",
             {"holes": [HOLE], "gun": {"pulse_width_s": 1e-9}}),
        Case("5001 holes", "POST", "/v1/plans",
             {"holes": [{"id": f"h{i}", "position": [0.5, 0, 0.3]} for i in range(5001)]}),
        Case("download 7400 s plan at 1000 Hz (10 s of it)", "GET", "/v1/plans/{id}/trajectory",
             params={"format": "csv", "rate_hz": 1000}, setup="long_plan", stream_s=10.0,
             expect=(200,)),
        Case("download 7400 s plan as json at 1000 Hz (10 s)", "GET",
             "/v1/plans/{id}/trajectory", params={"format": "json", "rate_hz": 1000},
             setup="long_plan", stream_s=10.0, expect=(200,)),
        Case("the big plan (legit, --big-holes): csv at 250 Hz (60 s)", "GET",
             "/v1/plans/{id}/trajectory", params={"format": "csv", "rate_hz": 250},
             setup="big_plan", stream_s=60.0, expect=(200,)),
        Case("timeout: 120 holes OCP in 0.3 s", "POST", "/v1/plans",
             {**small_plan(120, "ocp"), "options": {"timing": "ocp", "time_limit_s": 0.3}},
             expect=(503,)),
    ]


def long_plan(client: httpx.Client) -> str:
    """A legal plan of about 7400 s: 37 holes, 200 blows at 1 Hz each."""
    body = {**small_plan(37), "gun": {"frequency_hz": 1.0, "blows": 200}}
    body["options"] = {"timing": "ruckig", "time_limit_s": 60}
    r = client.post("/v1/plans", json=body, timeout=120)
    if r.status_code != 201:
        raise RuntimeError(f"the long plan failed: {r.status_code} {r.text[:300]}")
    return r.json()["id"]


BIG_HOLES = 5000
BIG_LIMIT_S = 600.0  # the server runs with RIVETPLAN_TIME_LIMIT_S at this (a 2-core machine)


def big_plan(client: httpx.Client) -> str:
    """The BIG_HOLES-hole plan in the background (202), polled until done."""
    body = big_pattern(BIG_HOLES)
    body["options"]["time_limit_s"] = BIG_LIMIT_S
    r = client.post("/v1/plans", json=body, timeout=120)
    if r.status_code != 202:
        raise RuntimeError(f"the big plan was not accepted: {r.status_code} {r.text[:300]}")
    pid, end = r.json()["id"], time.monotonic() + BIG_LIMIT_S + 60
    while time.monotonic() < end:
        p = client.get(f"/v1/plans/{pid}", timeout=30).json()
        if p["status"] != "running":
            if p["status"] != "done":
                raise RuntimeError(f"the big plan failed: {p['error']}")
            print(f"  (the {BIG_HOLES}-hole plan: cycle {p['summary']['cycle_time_s']:.0f} s, "
                  f"solved in {p['summary']['solve_time_s']:.1f} s)", flush=True)
            return pid
        time.sleep(1.0)
    raise RuntimeError(f"the big plan did not finish in {BIG_LIMIT_S + 60:g} s")


def next_small_plan_s(client: httpx.Client, limit_s: float = 30.0) -> float:
    """Seconds until a small plan succeeds (retrying), inf past `limit_s`."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < limit_s:
        try:
            if client.post("/v1/plans", json=small_plan(2), timeout=limit_s).status_code == 201:
                return time.perf_counter() - t0
        except httpx.TransportError:
            pass
        time.sleep(0.05)
    return float("inf")


@dataclass
class Outcome:
    name: str
    status: int | str
    code: str
    peak_rss_mb: float
    answer_s: float
    next_plan_s: float
    ok: bool
    note: str = ""


def run_case(server: ServerGroup, client: httpx.Client, case: Case,
             cache: dict) -> Outcome:
    path = case.path
    if case.setup in ("long_plan", "big_plan"):
        if case.setup not in cache:
            try:
                cache[case.setup] = (long_plan if case.setup == "long_plan" else
                                     big_plan)(client)
            except RuntimeError as exc:
                cache[case.setup] = None
                print(f"  (setup failed: {exc})", flush=True)
        if cache[case.setup] is None:
            return Outcome(case.name, "setup", "", 0.0, 0.0, float("inf"), False,
                           "its plan could not be made")
        path = path.format(id=cache[case.setup])
    server.watchdog.reset_window()
    t0 = time.perf_counter()
    status: int | str = "error"
    code, note = "", ""
    try:
        if case.stream_s:
            with client.stream(case.method, path, params=case.params, timeout=60) as r:
                status = r.status_code
                got, first = 0, None
                for chunk in r.iter_raw(65536):
                    first = first or time.perf_counter() - t0
                    got += len(chunk)
                    if time.perf_counter() - t0 > case.stream_s:
                        break
                answer = first if first is not None else time.perf_counter() - t0
                note = f"{got / 1e6:.1f} MB in {time.perf_counter() - t0:.1f} s"
        else:
            kw: dict = {"params": case.params, "timeout": 120}
            if isinstance(case.body, str):
                kw.update(content=case.body, headers={"content-type": "application/json"})
            elif case.body is not None:
                kw["json"] = case.body
            r = client.request(case.method, path, **kw)
            answer = time.perf_counter() - t0
            status = r.status_code
            if status >= 400:
                try:
                    code = r.json()["error"]["code"]
                except (ValueError, KeyError, TypeError):
                    code = "(not the error shape)"
    except httpx.HTTPError as exc:
        answer = time.perf_counter() - t0
        note = type(exc).__name__
    peak = server.watchdog.window_peak / 2**20
    nxt = next_small_plan_s(client) if server.alive() else float("inf")
    ok = (isinstance(status, int) and status in case.expect and server.alive()
          and not server.watchdog.fired and (status < 400 or bool(code)))
    return Outcome(case.name, status, code, peak, answer, nxt, ok, note)


def health_load(url: str, clients: int, seconds: float) -> dict:
    """`clients` threads POST small plans for `seconds`; /healthz and /readyz are timed."""
    stop = time.monotonic() + seconds
    counts = {"posts": 0, "post_errors": 0, "5xx": 0}
    lock = threading.Lock()
    body = small_plan(2)
    body["options"]["time_limit_s"] = 30

    def poster() -> None:
        with httpx.Client(base_url=url, timeout=60) as c:
            while time.monotonic() < stop:
                try:
                    r = c.post("/v1/plans", json=body)
                    with lock:
                        counts["posts"] += 1
                        counts["5xx"] += r.status_code >= 500
                        counts["post_errors"] += r.status_code not in (201, 503)
                except httpx.HTTPError:
                    with lock:
                        counts["post_errors"] += 1

    threads = [threading.Thread(target=poster, daemon=True) for _ in range(clients)]
    for t in threads:
        t.start()
    lat: dict[str, list[float]] = {"/healthz": [], "/readyz": []}
    with httpx.Client(base_url=url, timeout=10) as c:
        time.sleep(min(2.0, seconds / 10))  # the clients are all waiting
        while time.monotonic() < stop:
            for p in lat:
                t0 = time.perf_counter()
                try:
                    ok = c.get(p).status_code == 200
                except httpx.HTTPError:
                    ok = False
                lat[p].append(time.perf_counter() - t0 if ok else float("inf"))
            time.sleep(0.05)
    for t in threads:
        t.join(timeout=90)
    out = dict(counts)
    for p, v in lat.items():
        a = np.array(v) * 1000
        out[p] = {"n": len(a), "p50_ms": float(np.percentile(a, 50)),
                  "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max())}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--clients", type=int, default=100)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rss-limit-mb", type=float, default=2048.0)
    ap.add_argument("--cases", default="", help="comma-separated case names (default all)")
    ap.add_argument("--no-load", action="store_true")
    ap.add_argument("--big-holes", type=int, default=BIG_HOLES,
                    help="holes of the legit big plan whose download is timed")
    args = ap.parse_args()
    globals()["BIG_HOLES"] = args.big_holes
    with tempfile.TemporaryDirectory(prefix="rivetplan-abuse-") as tmp:
        server = ServerGroup(Path(tmp), rss_limit=int(args.rss_limit_mb * 2**20),
                             env={"RIVETPLAN_TIME_LIMIT_S": str(BIG_LIMIT_S)})
        server.start()
        print(f"server ready on {server.url}; group RSS at rest "
              f"{server.watchdog.peak / 2**20:.0f} MB (watchdog limit {args.rss_limit_mb:g} MB)")
        wanted = {c.strip() for c in args.cases.split(",") if c.strip()}
        results, cache = [], {}
        header = (f"{'case':50s} {'status':>6s} {'code':22s} {'peak RSS':>9s} {'answer':>8s} "
                  f"{'next plan':>9s}  ok")
        print(header)
        try:
            with httpx.Client(base_url=server.url) as client:
                for case in cases():
                    if wanted and case.name not in wanted:
                        continue
                    if not server.alive():
                        print(f"{case.name:50s} server is down")
                        results.append(Outcome(case.name, "down", "", 0, 0, float("inf"),
                                               False))
                        continue
                    o = run_case(server, client, case, cache)
                    results.append(o)
                    print(f"{o.name[:50]:50s} {o.status!s:>6s} {o.code[:22]:22s} "
                          f"{o.peak_rss_mb:7.0f}MB {o.answer_s:7.2f}s {o.next_plan_s:8.2f}s  "
                          f"{'yes' if o.ok else 'NO'} {o.note}", flush=True)
            if results:
                print(f"worst: peak RSS {max(o.peak_rss_mb for o in results):.0f} MB, answer "
                      f"{max(o.answer_s for o in results):.2f} s, next plan "
                      f"{max(o.next_plan_s for o in results):.2f} s; "
                      f"{sum(not o.ok for o in results)} of {len(results)} cases not as "
                      "expected; whole run's group peak "
                      f"{server.watchdog.peak / 2**20:.0f} MB")
            if not args.no_load and server.alive():
                print(f"load: {args.clients} clients POSTing small plans for {args.seconds:g} s")
                load = health_load(server.url, args.clients, args.seconds)
                for p in ("/healthz", "/readyz"):
                    s = load[p]
                    print(f"  {p:9s} n={s['n']:5d}  p50 {s['p50_ms']:7.1f} ms  p99 "
                          f"{s['p99_ms']:7.1f} ms  max {s['max_ms']:7.1f} ms")
                print(f"  posts {load['posts']}, 5xx {load['5xx']} (503 timeouts under "
                      f"overload), other errors {load['post_errors']}; group peak RSS "
                      f"{server.watchdog.peak / 2**20:.0f} MB; server up: {server.alive()}")
        finally:
            server.stop()
    return 0 if results and all(o.ok for o in results) else 1


if __name__ == "__main__":
    sys.exit(main())

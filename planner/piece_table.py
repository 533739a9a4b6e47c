"""A plan's segments as one table of constant-jerk pieces: the plan's trajectory evaluated at
any number of times in a few array operations, not one call per segment (the validator
evaluates a 1000-hole plan nine times, at ~10^5 times, over 2000 segments).

Bit for bit what each segment's own evaluation gives (`Profile.evaluate`, `evaluate_left`):
the same local times (plan time minus the segment's start), the same searches (a segment's
knots are found among all the plan's by a complex key, segment + 1j * local time, which numpy
orders lexicographically: first by segment, then by time) and the same arithmetic, row by row
(tests compare the two).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PieceTable:
    """Per segment (m of them): start [s], whether it is a move, the move's duration [s] and
    pieces (offsets into the piece and knot arrays); per piece (P in all): its knot time
    (local) [s], its state at that knot and its jerk, each (P, 3); per segment its first and
    last knot state (a move) or pose (a dwell), (m, 3) each."""

    starts: np.ndarray
    ends: np.ndarray  # each segment's start plus its duration, as the segment reports it
    is_move: np.ndarray
    duration: np.ndarray
    n_pieces: np.ndarray
    piece_off: np.ndarray
    knot_off: np.ndarray
    n_knots: np.ndarray
    knot_keys: np.ndarray  # complex (K,): segment + 1j * local knot time, every move's knots
    knot_t: np.ndarray  # (P + 1,): the last piece (zeros) stands for a move without pieces
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    jerk: np.ndarray
    first: tuple  # (q, qd, qdd) at each segment's start, each (m, 3)
    last: tuple  # ... at its end

    @staticmethod
    def of(segments, profiles) -> PieceTable:
        """The table of `segments`; profiles[k]: segment k's move's Profile, None for a
        dwell (which holds segments[k].q)."""
        m = len(segments)
        starts = np.array([s.t0 for s in segments], dtype=float)
        ends = starts + np.array([s.duration for s in segments], dtype=float)
        is_move = np.array([p is not None for p in profiles], dtype=bool)
        duration = np.array([float(p.knots[-1]) if p is not None else 0.0 for p in profiles])
        n_pieces = np.array([p.jerk.shape[0] if p is not None else 0 for p in profiles],
                            dtype=np.int64)
        n_knots = np.array([p.knots.size if p is not None else 0 for p in profiles],
                           dtype=np.int64)
        piece_off = np.concatenate([[0], np.cumsum(n_pieces)])[:m].astype(np.int64)
        knot_off = np.concatenate([[0], np.cumsum(n_knots)])[:m].astype(np.int64)
        moves = [p for p in profiles if p is not None]
        knots = np.concatenate([p.knots for p in moves]) if moves else np.zeros(0)
        keys = np.empty(knots.size, dtype=complex)
        keys.real = np.repeat(np.arange(m, dtype=float), n_knots)
        keys.imag = knots

        def pieces(name: str) -> np.ndarray:
            # one more piece, of zeros: the index of a move without pieces (it rests)
            rows = [getattr(p, name)[: p.jerk.shape[0]] for p in moves] + [np.zeros((1, 3))]
            return np.concatenate(rows)

        knot_t = np.concatenate([p.knots[: p.jerk.shape[0]] for p in moves] + [np.zeros(1)])

        def states_at(i: int) -> tuple:
            return tuple(
                np.array([getattr(p, f)[i] if p is not None else
                          (np.asarray(s.q, dtype=float) if f == "q" else np.zeros(3))
                          for s, p in zip(segments, profiles, strict=True)]).reshape(m, 3)
                for f in ("q", "qd", "qdd"))

        return PieceTable(starts, ends, is_move, duration, n_pieces, piece_off, knot_off,
                          n_knots, keys,
                          knot_t, pieces("q"), pieces("qd"), pieces("qdd"), pieces("jerk"),
                          states_at(0), states_at(-1))

    def evaluate(self, ts: np.ndarray, seg: np.ndarray, left: bool) -> tuple:
        """q, qd, qdd, jerk, each (n, 3), at plan times ts (n,) [s], the k-th in segment
        seg[k]: a move's state as its Profile's evaluate (left: evaluate_left) at
        ts - start, a dwell's pose at rest."""
        n = ts.size
        out = [np.zeros((n, 3)) for _ in range(4)]
        if n == 0:
            return tuple(out)
        moving = self.is_move[seg]
        rest = np.flatnonzero(~moving)
        out[0][rest] = self.first[0][seg[rest]]
        i = np.flatnonzero(moving)
        if i.size == 0:
            return tuple(out)
        s = seg[i]
        for o, x in zip(out, self.at_local(ts[i] - self.starts[s], s, left), strict=True):
            o[i] = x
        return tuple(out)

    def at_local(self, raw: np.ndarray, s: np.ndarray, left: bool = False) -> tuple:
        """q, qd, qdd, jerk, each (n, 3), of the moves s (n,) (segment indices) at their own
        times raw (n,) [s]: each as its Profile's evaluate (left: evaluate_left) at raw."""
        dur = self.duration[s]
        t = np.minimum(np.maximum(raw, 0.0), dur)
        key = np.empty(s.size, dtype=complex)
        key.real, key.imag = s, t
        pos = np.searchsorted(self.knot_keys, key, side="left" if left else "right")
        empty = self.n_pieces[s] == 0
        k = np.minimum(np.maximum(pos - self.knot_off[s] - 1, 0), self.n_pieces[s] - 1)
        piece = np.where(empty, self.knot_t.size - 1, self.piece_off[s] + k)
        tau = (t - self.knot_t[piece])[:, None]
        j, qdd, qd, q = self.jerk[piece], self.qdd[piece], self.qd[piece], self.q[piece]
        a = qdd + j * tau
        v = qd + (qdd + 0.5 * j * tau) * tau
        p = q + (qd + (0.5 * qdd + j * tau / 6.0) * tau) * tau
        if not left:
            off = ((raw < 0) | (raw > dur))[:, None]
            if off.any():  # at rest: the stored start or end state, no jerk
                end = (raw > dur)[:, None]
                first, last = ([x[s] for x in self.first], [x[s] for x in self.last])
                p = np.where(off, np.where(end, last[0], first[0]), p)
                v = np.where(off, np.where(end, last[1], first[1]), v)
                a = np.where(off, np.where(end, last[2], first[2]), a)
            j = np.where(off, 0.0, j)
        if empty.any():  # a move without pieces rests at its start
            e = np.flatnonzero(empty)
            p[e], v[e], a[e], j[e] = self.first[0][s[e]], 0.0, 0.0, 0.0
        return p, v, a, j

    def move_samples(self, step: float) -> tuple:
        """Every move's own times 0, step, 2 step, ... below its duration (as np.arange
        gives them) and its knots -> (times (n,) [s], segment indices (n,)): a stack for
        `at_local`."""
        moves = np.flatnonzero(self.is_move)
        counts = np.ceil(self.duration[moves] / step).astype(np.int64)
        first = np.repeat(np.cumsum(counts) - counts, counts)
        grid = (np.arange(int(counts.sum())) - first) * step
        return (np.concatenate([grid, self.knot_keys.imag]),
                np.concatenate([np.repeat(moves, counts),
                                np.repeat(np.arange(self.n_knots.size), self.n_knots)]))

    def breakpoints(self, total: float) -> np.ndarray:
        """Every segment boundary and every move's knots on the plan's clock, [s] (total:
        the plan's duration)."""
        move_start = np.repeat(self.starts, self.n_knots)
        return np.unique(np.concatenate([[0.0, total], np.column_stack(
            [self.starts, self.ends]).ravel(), move_start + self.knot_keys.imag]))

"""Numba kernels of the as-fabricated outline: a disc rolled along a row's bottom chain.

Floats and arrays only; the validated public interface is
:func:`anaglyph_caustics.geometry.as_fabricated`.

A *chain* is a polyline ``v_0 ... v_n`` (x, z), metres, that never goes back in x
(every segment has ``e_x >= 0``), with the material on its left (above it) and the tool on
its right (below it). :func:`roll_chains` rolls a disc of radius ``R`` along the chain on
the tool's side, from touching ``v_0`` on segment 0 to touching ``v_n`` on segment n - 1,
and returns the outline the disc leaves: the part of the chain it touches, and, where it
cannot follow the chain (a concave corner, a notch narrower than ``2R``), the arc of the
disc between the two points it rests on. That is the morphological closing of the
material by the disc (dilation of the air side by ``R`` followed by erosion), restricted
to one chain: the disc's centre moves along the chain's offset curve and jumps across
every notch of it. A 180° rotation of the chain (``(x, z) -> (-x, -z)``, order reversed)
puts the disc on the material's side, which turns the same roll into an opening (convex
corners rounded).

Each move of the disc is either a translation along a segment (its centre at distance R
along the segment's tool-side normal) or a rotation about a convex vertex; the first
point of the move where the disc would overlap a later segment of the chain (enter its
stadium, the segment dilated by R) ends it: the disc rests on two features, and the arc
between its two contact points, clockwise, is emitted as chords whose sagitta is at most
the chord tolerance (vertices on the circle).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

__all__ = ["roll_chains", "merge_short", "arc_step"]

#: Relative shrink of the disc when testing overlap, so that exact tangency is no contact.
_SHRINK = 1e-9


@njit(cache=True)
def arc_step(radius, tol):
    """Largest angle of a chord of a circle of ``radius`` whose sagitta is ``tol``, rad."""
    c = 1.0 - tol / radius
    if c <= -1.0:
        return math.pi
    return min(2.0 * math.acos(c), 0.5 * math.pi)


@njit(cache=True, inline="always")
def _dist2_seg(px, pz, ax, az, bx, bz):
    """Squared distance from point p to segment ab."""
    ex = bx - ax
    ez = bz - az
    l2 = ex * ex + ez * ez
    t = 0.0
    if l2 > 0.0:
        t = ((px - ax) * ex + (pz - az) * ez) / l2
        t = min(1.0, max(0.0, t))
    dx = px - ax - t * ex
    dz = pz - az - t * ez
    return dx * dx + dz * dz


@njit(cache=True)
def _line_entry(cx, cz, dx, dz, ax, az, bx, bz, r):
    """Earliest t in [0, 1] with dist(c + t d, segment ab) < r (inf if none)."""
    best = math.inf
    # the two end discs
    for k in range(2):
        px = ax if k == 0 else bx
        pz = az if k == 0 else bz
        fx = cx - px
        fz = cz - pz
        qa = dx * dx + dz * dz
        qb = 2.0 * (fx * dx + fz * dz)
        qc = fx * fx + fz * fz - r * r
        if qa == 0.0:
            if qc < 0.0:
                best = 0.0
            continue
        disc = qb * qb - 4.0 * qa * qc
        if disc <= 0.0:
            continue
        sq = math.sqrt(disc)
        t0 = (-qb - sq) / (2.0 * qa)
        t1 = (-qb + sq) / (2.0 * qa)
        if t1 > 0.0 and t0 < 1.0:
            best = min(best, max(t0, 0.0))
    # the rectangle |w| < r, 0 <= u <= L in the segment's frame
    ex = bx - ax
    ez = bz - az
    ln = math.sqrt(ex * ex + ez * ez)
    if ln > 0.0:
        ux = ex / ln
        uz = ez / ln
        u0 = (cx - ax) * ux + (cz - az) * uz
        du = dx * ux + dz * uz
        w0 = -(cx - ax) * uz + (cz - az) * ux
        dw = -dx * uz + dz * ux
        lo = 0.0
        hi = 1.0
        ok = True
        for k in range(2):
            v0 = u0 if k == 0 else w0
            dv = du if k == 0 else dw
            a = 0.0 if k == 0 else -r
            b = ln if k == 0 else r
            if dv == 0.0:
                if not (a < v0 < b):
                    ok = False
            else:
                ta = (a - v0) / dv
                tb = (b - v0) / dv
                if ta > tb:
                    ta, tb = tb, ta
                lo = max(lo, ta)
                hi = min(hi, tb)
        if ok and lo < hi:
            best = min(best, lo)
    return best


@njit(cache=True)
def _arc_entry(vx, vz, a0, sweep, rad, ax, az, bx, bz, r, cuts, srt):
    """Earliest angle s in [0, sweep] with dist(v + rad·(cos, sin)(a0 + s), ab) < r.

    ``cuts`` and ``srt`` are scratch arrays of at least 8 and 10 entries.
    """
    nc = 0
    # circle (v, rad) against the circles (a, r) and (b, r)
    for k in range(2):
        px = ax if k == 0 else bx
        pz = az if k == 0 else bz
        d = math.hypot(px - vx, pz - vz)
        if d == 0.0 or d >= rad + r or d <= abs(rad - r):
            continue
        base = math.atan2(pz - vz, px - vx)
        h = math.acos(max(-1.0, min(1.0, (d * d + rad * rad - r * r) / (2.0 * d * rad))))
        for sgn in (-1.0, 1.0):
            cuts[nc] = base + sgn * h
            nc += 1
    # and against the lines at distance r from ab
    ex = bx - ax
    ez = bz - az
    ln = math.sqrt(ex * ex + ez * ez)
    if ln > 0.0:
        nx = -ez / ln
        nz = ex / ln
        wv = (vx - ax) * nx + (vz - az) * nz
        phi = math.atan2(nz, nx)
        for side in (-1.0, 1.0):
            c = (side * r - wv) / rad
            if -1.0 < c < 1.0:
                h = math.acos(c)
                cuts[nc] = phi + h
                cuts[nc + 1] = phi - h
                nc += 2
    # relative angles in (0, sweep), sorted (insertion sort of at most 10)
    srt[0] = 0.0
    m = 1
    two_pi = 2.0 * math.pi
    for i in range(nc):
        s = (cuts[i] - a0) % two_pi
        if 0.0 < s < sweep:
            j = m
            while j > 1 and srt[j - 1] > s:
                srt[j] = srt[j - 1]
                j -= 1
            srt[j] = s
            m += 1
    srt[m] = sweep
    m += 1
    r2 = r * r
    for i in range(m - 1):
        s0 = srt[i]
        s1 = srt[i + 1]
        if s1 <= s0:
            continue
        sm = 0.5 * (s0 + s1)
        px = vx + rad * math.cos(a0 + sm)
        pz = vz + rad * math.sin(a0 + sm)
        if _dist2_seg(px, pz, ax, az, bx, bz) < r2:
            return s0
    return math.inf


@njit(cache=True)
def _emit(ox, oz, ol, n, cap, x, z, lab):
    """Append point (x, z) whose incoming segment has label ``lab`` (returns new n)."""
    if n < cap:
        ox[n] = x
        oz[n] = z
        ol[n] = lab
    return n + 1


@njit(cache=True)
def _roll_one(vx, vz, lab, rad, step, other, ox, oz, ol, cap, stats):
    """Roll one chain; returns the number of output points (may exceed ``cap``).

    ``ol[i]`` is the label of the output segment ending at point i (``ol[0]`` unused);
    ``stats``: [arcs emitted, 0, chain segments the disc passed over].
    """
    nseg = vx.size - 1
    r_in = rad * (1.0 - _SHRINK)
    cuts = np.empty(8)
    srt = np.empty(10)
    n = 0
    n = _emit(ox, oz, ol, n, cap, vx[0], vz[0], other)
    # state: along segment s from its point p (mode 0), or about vertex k from angle a (1)
    mode = 0
    s = 0
    px = vx[0]
    pz = vz[0]
    a = 0.0
    guard = 0
    while guard < 8 * (nseg + 4):
        guard += 1
        if mode == 0:
            ax, az = vx[s], vz[s]
            bx, bz = vx[s + 1], vz[s + 1]
            ex, ez = bx - ax, bz - az
            ln = math.sqrt(ex * ex + ez * ez)
            if ln == 0.0:
                if s == nseg - 1:
                    break
                s += 1
                continue
            nx, nz = ez / ln, -ex / ln  # tool side (right of travel)
            c0x, c0z = px + rad * nx, pz + rad * nz
            dx, dz = bx - px, bz - pz
            reach = max(c0x, c0x + dx) + rad
            tbest = math.inf
            fbest = -1
            f = s + 1
            while f < nseg and vx[f] <= reach:
                t = _line_entry(c0x, c0z, dx, dz, vx[f], vz[f], vx[f + 1], vz[f + 1], r_in)
                if t < tbest - 1e-12 or (t <= tbest + 1e-12 and f > fbest and t < math.inf):
                    tbest = t
                    fbest = f
                f += 1
            if fbest < 0:
                # reach the end vertex
                n = _emit(ox, oz, ol, n, cap, bx, bz, lab[s])
                if s == nseg - 1:
                    break
                mode = 1
                a = math.atan2(nz, nx)
                s += 1  # now: about vertex s (start of segment s)
                continue
            cx, cz = c0x + tbest * dx, c0z + tbest * dz
            qx, qz = cx - rad * nx, cz - rad * nz  # contact on s
            n = _emit(ox, oz, ol, n, cap, qx, qz, lab[s])
        else:
            # about vertex s (between segments s - 1 and s), from angle a to normal of s
            ex, ez = vx[s + 1] - vx[s], vz[s + 1] - vz[s]
            ln = math.sqrt(ex * ex + ez * ez)
            if ln == 0.0:
                mode = 0
                px, pz = vx[s], vz[s]
                continue
            target = math.atan2(-ex / ln, ez / ln)
            sweep = (target - a) % (2.0 * math.pi)
            if sweep > math.pi:
                sweep = 0.0
            qx, qz = vx[s], vz[s]
            tbest = math.inf
            fbest = -1
            if sweep > 0.0:
                reach = qx + 2.0 * rad
                f = s + 1
                lim2 = (rad + r_in) * (rad + r_in)
                while f < nseg and vx[f] <= reach:
                    if _dist2_seg(qx, qz, vx[f], vz[f], vx[f + 1], vz[f + 1]) >= lim2:
                        f += 1
                        continue
                    t = _arc_entry(qx, qz, a, sweep, rad, vx[f], vz[f], vx[f + 1], vz[f + 1],
                                   r_in, cuts, srt)
                    if t < tbest - 1e-15 or (t <= tbest + 1e-15 and f > fbest
                                             and t < math.inf):
                        tbest = t
                        fbest = f
                    f += 1
            if fbest < 0:
                mode = 0
                px, pz = qx, qz
                continue
            cx = qx + rad * math.cos(a + tbest)
            cz = qz + rad * math.sin(a + tbest)
        # the disc rests on the current contact q and on segment fbest: emit the arc
        ax, az = vx[fbest], vz[fbest]
        ex, ez = vx[fbest + 1] - ax, vz[fbest + 1] - az
        l2 = ex * ex + ez * ez
        t = 0.0 if l2 == 0.0 else min(1.0, max(0.0, ((cx - ax) * ex + (cz - az) * ez) / l2))
        hx, hz = ax + t * ex, az + t * ez
        a_old = math.atan2(qz - cz, qx - cx)
        a_new = math.atan2(hz - cz, hx - cx)
        sw = (a_old - a_new) % (2.0 * math.pi)
        k = int(math.ceil(sw / step - 1e-9))
        for i in range(1, k):
            ang = a_old - sw * i / k
            n = _emit(ox, oz, ol, n, cap, cx + rad * math.cos(ang), cz + rad * math.sin(ang),
                      other)
        if sw > 0.0:
            n = _emit(ox, oz, ol, n, cap, hx, hz, other)
            stats[0] += 1
        stats[2] += fbest - s - (1 if mode == 0 else 0)
        if t <= 0.0:
            mode = 1
            s = fbest
            a = math.atan2(cz - az, cx - ax)
        elif t >= 1.0:
            if fbest == nseg - 1:
                n = _emit(ox, oz, ol, n, cap, vx[nseg], vz[nseg], lab[fbest])
                break
            mode = 1
            s = fbest + 1
            a = math.atan2(cz - vz[s], cx - vx[s])
        else:
            mode = 0
            s = fbest
            px, pz = hx, hz
    return n


@njit(parallel=True, cache=True)
def roll_chains(vx, vz, lab, starts, rad, tol, other, cap_start, ox, oz, ol, out_n, stats):
    """Roll a disc of radius ``rad`` along every chain (see the module notes).

    Parameters
    ----------
    vx, vz : ndarray of shape (M,)
        Chain points, metres; chain c is ``starts[c]:starts[c + 1]``.
    lab : ndarray of shape (M,), int64
        Label of segment i of a chain (from its point i to i + 1); the last entry of each
        chain is unused.
    starts : ndarray of shape (C + 1,)
    rad, tol : float
        Disc radius and the chord tolerance of the arcs (sagitta), metres.
    other : int
        Label given to the arcs' chords.
    cap_start : ndarray of shape (C + 1,)
        Chain c may write ``cap_start[c]:cap_start[c + 1]`` of the outputs.
    ox, oz, ol : ndarray, outputs
        Output points and the label of the segment ending at each (first point: unused).
    out_n : ndarray of shape (C,), output
        Number of output points of each chain (more than its capacity: rerun with more).
    stats : ndarray of shape (C, 3), output
        Per chain: arcs emitted, 0, chain segments the disc passed over.
    """
    step = arc_step(rad, tol)
    for c in prange(starts.size - 1):
        a, b = starts[c], starts[c + 1]
        o0, o1 = cap_start[c], cap_start[c + 1]
        st = np.zeros(3, np.int64)
        out_n[c] = _roll_one(vx[a:b], vz[a:b], lab[a:b], rad, step, other, ox[o0:o1],
                             oz[o0:o1], ol[o0:o1], o1 - o0, st)
        for i in range(3):
            stats[c, i] = st[i]


@njit(parallel=True, cache=True)
def merge_short(vx, vz, lab, starts, tol, out_n):
    """Drop points so that no segment of a chain is shorter than ``tol``, in place.

    Walking each chain from its first point, a point closer than ``tol`` to the last kept
    point is dropped, and the merged segment takes the label of the longest piece it
    replaces (so a facet keeps its label across a dropped sliver). The first and last
    points are kept: if the last lies within ``tol`` of the last kept point, that one is
    dropped instead (unless it is the first). The kept points are compacted to the front
    of each chain's range (``lab[i]``: label of the segment ending at point i);
    ``out_n[c]`` is their number.
    """
    for c in prange(starts.size - 1):
        a, b = starts[c], starts[c + 1]
        m = b - a
        if m == 0:
            out_n[c] = 0
            continue
        k = 1  # point a is kept
        pend_lab = -1
        pend_len = -1.0
        last_lab = -1  # label and length of the last kept segment
        last_len = 0.0
        for i in range(1, m):
            x = vx[a + i]
            z = vz[a + i]
            piece = math.hypot(x - vx[a + i - 1], z - vz[a + i - 1])
            if piece > pend_len:
                pend_len = piece
                pend_lab = lab[a + i]
            d = math.hypot(x - vx[a + k - 1], z - vz[a + k - 1])
            if d < tol:
                if i < m - 1:
                    continue
                if k > 1:  # the chain's last point stays; drop the last kept one
                    k -= 1
                    if last_len > pend_len:
                        pend_lab = last_lab
                        pend_len = last_len
            vx[a + k] = x
            vz[a + k] = z
            lab[a + k] = pend_lab
            last_lab = pend_lab
            last_len = pend_len
            k += 1
            pend_lab = -1
            pend_len = -1.0
        out_n[c] = k

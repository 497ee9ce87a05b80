"""Edge-keeping denoising of scanner stations along the beam, on flat arrays.

A laser scanner measures a direction exactly and a range with noise, so a station is smoothed
by moving each point along its own beam only (its direction is kept). The new range comes from a
robust local plane fitted to the beams around it. A plane ``n . (x - o) = d`` seen from the
scanner origin ``o`` has ``1 / r = g . u`` for every beam direction ``u`` (``g = n / d``), so the
fit is a linear least-squares problem in ``g`` (three unknowns, Cramer's rule, no eigenvectors),
exact for planes at any incidence angle: a tilted or grazing wall comes out flat, not pulled
towards the centre of the window.

Neighbours are the ``(2h + 1)^2`` window of the range image for structured stations (PTX, E57
grids) and the k nearest points for unstructured ones. The weights keep edges: a Gaussian in
pixels, a biweight on the range difference to the centre beam (a depth jump to a surface
behind or in front gets no say), and then iteratively re-weighted least squares with Tukey's
biweight on the range residuals, scaled by their median absolute deviation (Huber 1981;
the robust local fits of Fleishman, Cohen-Or and Silva, "Robust moving least-squares fitting
with sharp features", SIGGRAPH 2005). At a corner each point therefore lands on the plane of the
side it belongs to (the majority of its window), and the corner stays sharp. Points whose fit
is not trusted (too few neighbours, the beam almost in the plane) keep their range.

That robust fit walks every window and re-weights it three times, yet most windows of a scan
lie on one smooth surface, where it finds the plain weighted least-squares plane anyway. So a
grid station is first fitted by blocks (:func:`_block_fits`: the window sums of the normal
equations from separable passes over the range image, no per-window gather), and only the
windows whose plane leaves more scatter than the station's noise allows (edges, depth jumps,
clutter, outliers: about half of them on the demo theatre) are fitted robustly.

Besides the smoothed positions the fit gives, per point, the plane normal (towards the scanner),
the plane distance, and a robust noise scale (MAD of the range residuals): the fusion and the
depth-jump test of :mod:`addon.core.fuse` use them.

Data form: ``points`` (k, 3) float64 in the common frame, ``origin`` (3,) float64, the range
image ``image`` (rows, columns) int32 of point indices (-1: no return).

References
----------
B. Curless, M. Levoy, "A volumetric method for building complex models from range images"
(SIGGRAPH 1996): noise is along the line of sight. S. Fleishman, D. Cohen-Or, C. Silva (2005),
robust MLS with sharp features. C. Tomasi, R. Manduchi, "Bilateral filtering for gray and color
images" (ICCV 1998).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

#: Tukey biweight cut-off in robust (MAD) sigmas: 4.685 gives 95 % efficiency on Gaussian noise.
TUKEY_C = 4.685
#: Points whose fitted plane is seen at more than this angle keep their range (1/cos blows up).
MAX_FIT_INCIDENCE_DEG = 84.0
#: A neighbour whose range jumps more than a plane at this incidence angle allows is on another
#: surface (tan 86 degrees: 14 times the beam spacing times the range).
MAX_PLAUSIBLE_INCIDENCE_DEG = 86.0


@dataclass
class StationFit:
    """The local plane fitted around every point of one station.

    Attributes
    ----------
    positions : (k, 3) float64
        The denoised points (moved along their beams), common frame.
    normals : (k, 3) float32
        Unit plane normals, facing the scanner; zero where no plane was fitted.
    offsets : (k,) float64
        The plane is ``normals[i] . x = offsets[i]``: a point ``y`` lies
        ``normals[i] . y - offsets[i]`` in front of it (towards the scanner).
    sigma : (k,) float32
        Robust range-noise scale of the fit (1.4826 MAD of the residuals, file units); 0 where
        no plane was fitted.
    fitted : (k,) bool
        Whether the point was moved (a trusted fit).
    noise : (k,) float32
        The station's range noise at each point's range (:func:`noise_model`), file units.
    outliers : (k,) bool or None
        Points whose window fitted a trusted plane (robust scale within the noise allowance)
        that they lie off by more than the allowed move: a range outlier on a surface, kept at
        its measured range here (the fusion leaves them out of the mesh). None: not known.
    """

    positions: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    sigma: np.ndarray
    fitted: np.ndarray
    noise: np.ndarray
    outliers: np.ndarray | None = None


def range_image(grid_shape, grid_index: np.ndarray, n_points: int) -> np.ndarray:
    """(rows, columns) int32 image of point indices of a structured station, -1 where empty."""
    rows, cols = (int(v) for v in grid_shape)
    grid_index = np.asarray(grid_index, dtype=np.int64)
    if len(grid_index) != n_points:
        raise ValueError(f"grid_index has {len(grid_index)} cells for {n_points} points")
    if len(grid_index) and (grid_index.min() < 0 or grid_index.max() >= rows * cols):
        raise ValueError(f"grid_index outside the {rows} x {cols} grid")
    image = np.full(rows * cols, -1, np.int32)
    image[grid_index] = np.arange(n_points, dtype=np.int32)
    return image.reshape(rows, cols)


@njit(cache=True, inline="always")
def _median(values, k):
    """Median of ``values[:k]`` (k >= 1), sorting them in place (insertion sort: k is small)."""
    for i in range(1, k):
        v = values[i]
        j = i - 1
        while j >= 0 and values[j] > v:
            values[j + 1] = values[j]
            j -= 1
        values[j + 1] = v
    if k % 2:
        return values[k // 2]
    return 0.5 * (values[k // 2 - 1] + values[k // 2])


@njit(cache=True, inline="always")
def _solve_symmetric3(s00, s01, s02, s11, s12, s22, t0, t1, t2):
    """Solve S g = t for a symmetric 3x3 S (its upper triangle) by Cramer's rule, shared by the
    robust and the block fits. Returns (ok, g0, g1, g2); not ok when S is near singular
    (|det| at most 1e-10 of its diagonal's product: the window's beams are nearly parallel)."""
    det = (s00 * (s11 * s22 - s12 * s12) - s01 * (s01 * s22 - s12 * s02)
           + s02 * (s01 * s12 - s11 * s02))
    scale = s00 * s11 * s22
    if not (scale > 0.0) or abs(det) <= 1e-10 * scale:
        return False, 0.0, 0.0, 0.0
    g0 = (t0 * (s11 * s22 - s12 * s12) - s01 * (t1 * s22 - s12 * t2)
          + s02 * (t1 * s12 - s11 * t2)) / det
    g1 = (s00 * (t1 * s22 - s12 * t2) - t0 * (s01 * s22 - s12 * s02)
          + s02 * (s01 * t2 - t1 * s02)) / det
    g2 = (s00 * (s11 * t2 - t1 * s12) - s01 * (s01 * t2 - t1 * s02)
          + t0 * (s01 * s12 - s11 * s02)) / det
    return True, g0, g1, g2


@njit(cache=True, inline="always")
def _fit_plane(ox, oy, oz, ux, uy, uz, ri, gx, gy, gz, gr, w0, m, iterations, out, res):
    """Robust fit of ``1 / r = g . u`` to ``m`` gathered beams; writes the result into ``out``.

    ``(ux, uy, uz)`` is the centre beam (unit), ``ri`` its range; ``gx..gz`` (m,) unit
    directions and ``gr`` (m,) ranges of the neighbours (centre included), ``w0`` (m,) their
    prior weights (modified: they become the final weights). ``out`` (8,): g (3), new range,
    MAD sigma, effective neighbour count, ok flag, residual of the centre. ``res`` (>= 6 m,) is
    scratch space: the residuals, then each beam's coordinates in the local basis and its
    inverse range, computed once rather than three times per re-weighting step (the fit was
    about half of the denoising's time), then the residuals in beam order.
    """
    # local basis (u, e1, e2) around the centre beam: the columns of the normal equations are
    # then of similar size once the tangential ones are scaled (conditioning)
    if abs(ux) < 0.9:
        ax, ay, az = 1.0, 0.0, 0.0
    else:
        ax, ay, az = 0.0, 1.0, 0.0
    e1x, e1y, e1z = uy * az - uz * ay, uz * ax - ux * az, ux * ay - uy * ax
    n1 = math.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
    e1x, e1y, e1z = e1x / n1, e1y / n1, e1z / n1
    e2x, e2y, e2z = uy * e1z - uz * e1y, uz * e1x - ux * e1z, ux * e1y - uy * e1x
    ca = res[m:2 * m]
    cb = res[2 * m:3 * m]
    cc = res[3 * m:4 * m]
    cy = res[4 * m:5 * m]
    resid = res[5 * m:6 * m]
    # scale of the tangential offsets
    spread = 0.0
    for j in range(m):
        b = gx[j] * e1x + gy[j] * e1y + gz[j] * e1z
        c = gx[j] * e2x + gy[j] * e2y + gz[j] * e2z
        cb[j] = b
        cc[j] = c
        spread = max(spread, abs(b), abs(c))
    out[6] = 0.0
    if spread <= 0.0:
        return
    inv_s = 1.0 / spread
    for j in range(m):
        ca[j] = gx[j] * ux + gy[j] * uy + gz[j] * uz
        cb[j] = cb[j] * inv_s
        cc[j] = cc[j] * inv_s
        cy[j] = 1.0 / gr[j]
    g0 = g1 = g2 = 0.0
    sigma = 0.0
    wsum = 0.0
    for it in range(iterations + 1):
        s00 = s01 = s02 = s11 = s12 = s22 = 0.0
        t0 = t1 = t2 = 0.0
        wsum = 0.0
        for j in range(m):
            w = w0[j]
            if w <= 0.0:
                continue
            a = ca[j]
            b = cb[j]
            c = cc[j]
            # residuals in 1/r are residuals in r divided by r^2; the window's ranges are close
            # to the centre's once the prior has cut depth jumps, so one factor ri^4 (dropped)
            # stands for all (a per-sample r^4 would hand a far outlier 16x the weight at 2x)
            y = cy[j]
            ww = w
            s00 += ww * a * a
            s01 += ww * a * b
            s02 += ww * a * c
            s11 += ww * b * b
            s12 += ww * b * c
            s22 += ww * c * c
            t0 += ww * a * y
            t1 += ww * b * y
            t2 += ww * c * y
            wsum += w
        ok, g0, g1, g2 = _solve_symmetric3(s00, s01, s02, s11, s12, s22, t0, t1, t2)
        if not ok:
            return
        # range residuals and their robust scale (median absolute deviation)
        k = 0
        for j in range(m):
            if w0[j] <= 0.0:
                continue
            a = ca[j]
            b = cb[j]
            c = cc[j]
            q = g0 * a + g1 * b + g2 * c
            res[k] = abs(gr[j] - 1.0 / q) if q > 0.0 else math.inf
            resid[j] = res[k]              # the median sorts res: kept for the re-weighting
            k += 1
        if k == 0:
            return
        sigma = 1.4826 * _median(res, k)
        # floor: a perfect fit (no noise) must not give a zero scale that rejects rounding
        sigma = max(sigma, 1e-6 * ri)
        if it == iterations:
            break
        cut = TUKEY_C * sigma
        for j in range(m):
            if w0[j] <= 0.0:
                continue
            # (infinite where the plane is behind the scanner along the beam: weight 0)
            e = resid[j] / cut
            w0[j] = w0[j] * (1.0 - e * e) ** 2 if e < 1.0 else 0.0
    if not (g0 > 0.0):
        return
    # g in the common frame: g0 u + g1/s e1 + g2/s e2
    gxx = g0 * ux + g1 * inv_s * e1x + g2 * inv_s * e2x
    gyy = g0 * uy + g1 * inv_s * e1y + g2 * inv_s * e2y
    gzz = g0 * uz + g1 * inv_s * e1z + g2 * inv_s * e2z
    gn = math.sqrt(gxx * gxx + gyy * gyy + gzz * gzz)
    out[0], out[1], out[2] = gxx, gyy, gzz
    out[3] = 1.0 / g0                         # the plane's range along the centre beam
    out[4] = sigma
    out[5] = wsum
    # cos(incidence) = g . u / |g|
    out[6] = 1.0 if g0 / gn >= math.cos(math.radians(MAX_FIT_INCIDENCE_DEG)) else 0.0
    out[7] = ri - out[3]
    if abs(out[7]) > TUKEY_C * sigma:
        out[6] = 0.0                          # the plane is another surface's: leave the point


@njit(cache=True, inline="always")
def _prior_weights(ux, uy, uz, ri, gx, gy, gz, gr, w0, m, tau):
    """Multiply the prior weights ``w0`` (m,) by the range biweight; returns the support.

    A neighbour whose range differs from the centre's by more than ``tau``, or by more than a
    plane seen at ``MAX_PLAUSIBLE_INCIDENCE_DEG`` could make over the angle between the two
    beams, is on another surface: weight 0. The support is the count of neighbours left.
    """
    slope = math.tan(math.radians(MAX_PLAUSIBLE_INCIDENCE_DEG))
    support = 0
    for j in range(m):
        dr = abs(gr[j] - ri)
        e = dr / tau
        if e >= 1.0:
            w0[j] = 0.0
            continue
        dot = min(1.0, gx[j] * ux + gy[j] * uy + gz[j] * uz)
        if not _plausible_step(dr, ri, dot, slope):
            w0[j] = 0.0
        else:
            w0[j] = w0[j] * (1.0 - e * e) ** 2
            support += 1
    return support


@njit(cache=True, inline="always")
def _plausible_step(dr, ri, dot, slope):
    """``dr <= slope * ri * acos(dot) + 1e-6 * ri``: a range step a plane could make between two
    beams ``acos(dot)`` apart.

    The arc cosine is taken only when the chord ``sqrt(2 - 2 dot)``, a lower bound of the
    angle (2 sin(a / 2) <= a), cannot decide with a margin of 0.1 % far beyond rounding: in a
    window on one surface the step is millimetres against decimetres allowed, and the
    robust fit spent about a fifth of its time on 33 arc cosines per point.
    """
    if dr <= 0.999 * slope * ri * math.sqrt(max(2.0 - 2.0 * dot, 0.0)) + 1e-6 * ri:
        return True
    return dr <= slope * ri * math.acos(dot) + 1e-6 * ri


@njit(cache=True, inline="always")
def _store_fit(i, out, ox, oy, oz, ux, uy, uz, out_pos, out_nrm, out_off, out_sig, out_ok):
    """Write point i's fitted plane (``out`` from :func:`_fit_plane`) to the output arrays: the
    point moved along its beam (ux, uy, uz) from the origin o to the fitted range, the normal
    facing the scanner, the plane's offset, its scatter."""
    rn = out[3]                # accepted or not by _accept, against the station's noise
    out_pos[i, 0], out_pos[i, 1], out_pos[i, 2] = ox + rn * ux, oy + rn * uy, oz + rn * uz
    gn = math.sqrt(out[0] ** 2 + out[1] ** 2 + out[2] ** 2)
    # plane n . (x - o) = 1/|g| with n = g/|g| pointing away: flip to face the scanner
    nx, ny, nz = -out[0] / gn, -out[1] / gn, -out[2] / gn
    out_nrm[i, 0], out_nrm[i, 1], out_nrm[i, 2] = nx, ny, nz
    out_off[i] = nx * ox + ny * oy + nz * oz - 1.0 / gn
    out_sig[i] = out[4]
    out_ok[i] = True


@njit(cache=True, inline="always")
def _window(image, r, c, half, wrap, found, slots):
    """The points of the ``(2 half + 1)^2`` window of the range image around pixel (r, c).

    ``image`` (rows, cols) int32, -1 where empty. Fills ``found[:m]`` with the window's point
    indices in row-major order (empty pixels and rows beyond the image left out; columns beyond
    it wrap round when ``wrap``, else are left out) and ``slots[:m]`` with their place in the
    window, ``(dr + half) * (2 half + 1) + dc + half``; returns m. Both buffers hold at least
    ``(2 half + 1)^2``. The one window walk of the denoising, the blend test
    (:mod:`addon.core.fuse.blends`) and the cover look-up (:mod:`addon.core.fuse.overlap`).
    """
    rows, cols = image.shape
    width = 2 * half + 1
    m = 0
    for dr in range(-half, half + 1):
        rr = r + dr
        if rr < 0 or rr >= rows:
            continue
        for dc in range(-half, half + 1):
            cc = c + dc
            if cc < 0 or cc >= cols:
                if not wrap:
                    continue
                cc = cc % cols
            j = image[rr, cc]
            if j < 0:
                continue
            found[m] = j
            slots[m] = (dr + half) * width + dc + half
            m += 1
    return m


#: Block fit (:func:`_block_fits`): a window whose weighted least-squares plane (the robust
#: fit's pixel Gaussian, no range prior, no re-weighting) leaves a scatter within this many
#: times the station's noise at its range is one surface, and that plane is its fit; the
#: others (edges, depth jumps, clutter, outliers) get the robust fit. Measured on the demo
#: (bench_fusion.py): 1.1 kept RMS, p95, the max and double layers at or below the robust
#: fit's at 300 k; 1.25 let crease windows through (max 79.5 -> 81.5 mm).
BLOCK_SCATTER = 1.1
#: ... and only windows this full (share of their pixels with a return) take the block fit.
BLOCK_FILL = 0.8
#: One point in this many is fitted robustly first, for the station's noise (the yardstick).
BLOCK_SAMPLE = 8
#: Tiles of the range image that share one frame for the block sums, in pixels.
BLOCK_TILE = 32


@njit(cache=True, parallel=True)
def _block_fits(image, points, origin, half, wrap, tile, out_g, out_rn, out_sig, out_n):
    """Weighted least-squares plane ``1 / r = g . u`` of every pixel's window, without a gather.

    The normal equations of a window are weighted sums of per-beam products, and the robust
    fit's pixel Gaussian is separable: so each tile of ``tile`` x ``tile`` pixels (plus the
    window's reach) computes the 11 products once per pixel and sums them along the rows, then
    along the columns, 2 (2 half + 1) multiply-adds per product instead of a (2 half + 1)^2
    window walk with a square root, four divisions and an arc cosine per neighbour. The
    products are taken in the frame of the tile's mean beam (tangential axes scaled to about
    1), so the small spread of directions in a window keeps the 3 x 3 system well conditioned.
    About 30 times cheaper per point than :func:`_denoise_image` (one thread, 300 k demo).

    ``image`` (rows, cols) int32, ``points`` (k, 3), ``origin`` (3,). Writes per point: ``out_g``
    (k, 3) the plane's g in the common frame, ``out_rn`` (k,) its range along the point's beam,
    ``out_sig`` (k,) the range scatter ``r^2 sqrt(RSS_w / (W - 3 W2 / W))`` of the window (RSS_w
    of the inverse ranges, W and W2 the sums of the weights and of their squares), ``out_n``
    (k,) the window's point count; 0 where no plane (too few points, singular, behind the
    scanner).
    """
    rows, cols = image.shape
    n_tr = (rows + tile - 1) // tile
    n_tc = (cols + tile - 1) // tile
    ox, oy, oz = origin[0], origin[1], origin[2]
    w = tile + 2 * half
    k = 2 * half + 1
    # the robust fit's pixel Gaussian (window edge at 1.5 sigma), one axis of it
    pix = np.empty(k)
    for d in range(k):
        pix[d] = math.exp(-0.5 * (d - half) ** 2 / (max(half, 1) / 1.5) ** 2)
    for t in prange(n_tr * n_tc):
        acc = np.empty(13)
        tr = t // n_tc
        tc = t - tr * n_tc
        r0 = tr * tile
        c0 = tc * tile
        r1 = min(r0 + tile, rows)
        c1 = min(c0 + tile, cols)
        # the block: the tile and its window reach; u (3) and 1 / r per pixel, 0 where empty
        blk = np.zeros((w, w, 4))
        mx = my = mz = 0.0
        for br in range(w):
            rr = r0 - half + br
            if rr < 0 or rr >= rows:
                continue
            for bc in range(w):
                cc = c0 - half + bc
                if cc < 0 or cc >= cols:
                    if not wrap:
                        continue
                    cc = cc % cols
                j = image[rr, cc]
                if j < 0:
                    continue
                px, py, pz = points[j, 0] - ox, points[j, 1] - oy, points[j, 2] - oz
                rj = math.sqrt(px * px + py * py + pz * pz)
                if rj <= 0.0:
                    continue
                blk[br, bc, 0] = px / rj
                blk[br, bc, 1] = py / rj
                blk[br, bc, 2] = pz / rj
                blk[br, bc, 3] = 1.0 / rj
                mx += px / rj
                my += py / rj
                mz += pz / rj
        mn = math.sqrt(mx * mx + my * my + mz * mz)
        if mn <= 0.0:
            continue
        ux, uy, uz = mx / mn, my / mn, mz / mn
        if abs(ux) < 0.9:
            ax, ay, az = 1.0, 0.0, 0.0
        else:
            ax, ay, az = 0.0, 1.0, 0.0
        e1x, e1y, e1z = uy * az - uz * ay, uz * ax - ux * az, ux * ay - uy * ax
        n1 = math.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
        e1x, e1y, e1z = e1x / n1, e1y / n1, e1z / n1
        e2x, e2y, e2z = uy * e1z - uz * e1y, uz * e1x - ux * e1z, ux * e1y - uy * e1x
        # tile frame coordinates; spread: the largest tangential offset
        spread = 0.0
        for br in range(w):
            for bc in range(w):
                if blk[br, bc, 3] == 0.0:
                    continue
                gx, gy, gz = blk[br, bc, 0], blk[br, bc, 1], blk[br, bc, 2]
                b = gx * e1x + gy * e1y + gz * e1z
                c = gx * e2x + gy * e2y + gz * e2z
                blk[br, bc, 0] = gx * ux + gy * uy + gz * uz
                blk[br, bc, 1] = b
                blk[br, bc, 2] = c
                spread = max(spread, abs(b), abs(c))
        inv_s = 1.0 / spread if spread > 0.0 else 1.0
        # per-pixel products: A A, A B, A C, B B, B C, C C, A y, B y, C y, y y, 1
        prod = np.zeros((w, w, 11))
        for br in range(w):
            for bc in range(w):
                y = blk[br, bc, 3]
                if y == 0.0:
                    continue
                a = blk[br, bc, 0]
                b = blk[br, bc, 1] * inv_s
                c = blk[br, bc, 2] * inv_s
                pp = prod[br, bc]
                pp[0] = a * a
                pp[1] = a * b
                pp[2] = a * c
                pp[3] = b * b
                pp[4] = b * c
                pp[5] = c * c
                pp[6] = a * y
                pp[7] = b * y
                pp[8] = c * y
                pp[9] = y * y
                pp[10] = 1.0
        # the window's weighted sums by the separable pixel Gaussian: along the rows, then the
        # columns (13: the 11 with weights w, then sum w^2 and the plain count)
        hor = np.zeros((w, tile, 13))
        for br in range(w):
            for cc in range(c1 - c0):
                hh = hor[br, cc]
                for d in range(k):
                    pp = prod[br, cc + d]
                    if pp[10] == 0.0:
                        continue
                    wd = pix[d]
                    for q in range(11):
                        hh[q] += wd * pp[q]
                    hh[11] += wd * wd
                    hh[12] += 1.0
        for r in range(r0, r1):
            for c in range(c0, c1):
                i = image[r, c]
                if i < 0:
                    continue
                out_n[i] = 0
                out_sig[i] = 0.0
                out_rn[i] = 0.0
                out_g[i, 0] = out_g[i, 1] = out_g[i, 2] = 0.0
                br = r - r0 + half
                bc = c - c0 + half
                yc = blk[br, bc, 3]
                if yc == 0.0:
                    continue
                for q in range(13):
                    acc[q] = 0.0
                for d in range(k):
                    hh = hor[br - half + d, c - c0]
                    wd = pix[d]
                    for q in range(11):
                        acc[q] += wd * hh[q]
                    acc[11] += wd * wd * hh[11]
                    acc[12] += hh[12]
                s00, s01, s02, s11, s12, s22 = acc[0], acc[1], acc[2], acc[3], acc[4], acc[5]
                t0, t1, t2, yy = acc[6], acc[7], acc[8], acc[9]
                wsum, w2sum = acc[10], acc[11]
                n = int(round(acc[12]))
                if n < 6:
                    continue
                ok, g0, g1, g2 = _solve_symmetric3(s00, s01, s02, s11, s12, s22, t0, t1, t2)
                if not ok:
                    continue
                # residual sum of squares from the sums: yy - 2 g . t + g^T S g
                gsg = (g0 * g0 * s00 + g1 * g1 * s11 + g2 * g2 * s22
                       + 2.0 * (g0 * g1 * s01 + g0 * g2 * s02 + g1 * g2 * s12))
                rss = max(yy - 2.0 * (g0 * t0 + g1 * t1 + g2 * t2) + gsg, 0.0)
                q = (g0 * blk[br, bc, 0] + g1 * blk[br, bc, 1] * inv_s + g2 * blk[br, bc, 2] * inv_s)
                if not (q > 0.0):
                    continue
                ri = 1.0 / yc
                out_g[i, 0] = g0 * ux + g1 * inv_s * e1x + g2 * inv_s * e2x
                out_g[i, 1] = g0 * uy + g1 * inv_s * e1y + g2 * inv_s * e2y
                out_g[i, 2] = g0 * uz + g1 * inv_s * e1z + g2 * inv_s * e2z
                out_rn[i] = 1.0 / q
                # E[RSS_w] = sigma^2 (sum w - sum w h) and sum w h is about 3 sum w^2 / sum w
                dof = wsum - 3.0 * w2sum / wsum
                out_sig[i] = ri * ri * math.sqrt(rss / dof) if dof > 0.0 else 0.0
                out_n[i] = n


@njit(cache=True, parallel=True)
def _unit_beams(points, origin):
    """(k, 4) float64: each point's unit beam from ``origin`` and its range (0 where the
    range is 0), by the very operations the window walk used, so the fits are unchanged."""
    k = points.shape[0]
    out = np.zeros((k, 4))
    ox, oy, oz = origin[0], origin[1], origin[2]
    for j in prange(k):
        qx, qy, qz = points[j, 0] - ox, points[j, 1] - oy, points[j, 2] - oz
        rj = math.sqrt(qx * qx + qy * qy + qz * qz)
        if rj <= 0.0:
            continue
        out[j, 0], out[j, 1], out[j, 2], out[j, 3] = qx / rj, qy / rj, qz / rj, rj
    return out


@njit(cache=True, parallel=True)
def _denoise_image(image, points, beams, origin, half, iterations, wrap, todo,
                   out_pos, out_nrm, out_off, out_sig, out_ok):
    """The robust fit of the ``todo`` (k,) points of a grid station; ``beams`` (k, 4): each
    point's unit beam and range (:func:`_unit_beams`), computed once rather than once for
    every window a point is in (25 square roots and 75 divisions per point)."""
    rows, cols = image.shape
    size = (2 * half + 1) ** 2
    ox, oy, oz = origin[0], origin[1], origin[2]
    # pixel Gaussian: the window edge at 1.5 sigma
    pix_sigma2 = (max(half, 1) / 1.5) ** 2
    width = 2 * half + 1
    pix_weight = np.empty(size)
    for dr in range(-half, half + 1):
        for dc in range(-half, half + 1):
            pix_weight[(dr + half) * width + dc + half] = math.exp(-0.5 * (dr * dr + dc * dc) / pix_sigma2)
    slope = math.tan(math.radians(MAX_PLAUSIBLE_INCIDENCE_DEG))
    for r in prange(rows):
        gx = np.empty(size)
        gy = np.empty(size)
        gz = np.empty(size)
        gr = np.empty(size)
        w0 = np.empty(size)
        d1 = np.empty(8)
        out = np.empty(8)
        res = np.empty(6 * size)
        found = np.empty(size, np.int64)
        slots = np.empty(size, np.int64)
        for c in range(cols):
            i = image[r, c]
            if i < 0 or not todo[i]:
                continue
            px, py, pz = points[i, 0] - ox, points[i, 1] - oy, points[i, 2] - oz
            ri = math.sqrt(px * px + py * py + pz * pz)
            out_pos[i, 0], out_pos[i, 1], out_pos[i, 2] = points[i, 0], points[i, 1], points[i, 2]
            out_ok[i] = False
            out_sig[i] = 0.0
            out_nrm[i, 0] = out_nrm[i, 1] = out_nrm[i, 2] = 0.0
            out_off[i] = 0.0
            if ri <= 0.0:
                continue
            ux, uy, uz = px / ri, py / ri, pz / ri
            m = 0
            n1 = 0
            for w in range(_window(image, r, c, half, wrap, found, slots)):
                j = found[w]
                rj = beams[j, 3]
                if rj <= 0.0:
                    continue
                gx[m], gy[m], gz[m], gr[m] = beams[j, 0], beams[j, 1], beams[j, 2], rj
                w0[m] = pix_weight[slots[w]]
                if max(abs(slots[w] // width - half), abs(slots[w] % width - half)) == 1:
                    # only differences a surface could make count (see _prior_weights)
                    qx, qy, qz = points[j, 0] - ox, points[j, 1] - oy, points[j, 2] - oz
                    dot = min(1.0, (qx * ux + qy * uy + qz * uz) / rj)
                    if _plausible_step(abs(rj - ri), ri, dot, slope):
                        d1[n1] = abs(rj - ri)
                        n1 += 1
                m += 1
            if m < 6 or n1 < 3:
                continue               # an isolated return: nothing to fit it to
            # range prior: a biweight on the range difference, scaled by a low quantile of the
            # differences to the 8 neighbours (a grazing wall changes range fast, a depth jump
            # is an outlier among them) times the window radius
            # the third smallest of (up to) 8: on a depth-jump edge up to 3 neighbours lie on the
            # other surface, and the median of 4 + 4 would straddle the jump
            _median(d1, n1)                  # sorts d1[:n1]
            tau = 3.0 * half * d1[2] + 1e-4 * ri
            support = _prior_weights(ux, uy, uz, ri, gx, gy, gz, gr, w0, m, tau)
            if support < 6:
                continue
            _fit_plane(ox, oy, oz, ux, uy, uz, ri, gx, gy, gz, gr, w0, m, iterations, out, res)
            if out[6] == 0.0:
                continue
            _store_fit(i, out, ox, oy, oz, ux, uy, uz, out_pos, out_nrm, out_off, out_sig, out_ok)


@njit(cache=True, parallel=True)
def _denoise_lists(offsets, neighbours, points, origin, iterations,
                   out_pos, out_nrm, out_off, out_sig, out_ok):
    n = len(points)
    ox, oy, oz = origin[0], origin[1], origin[2]
    slope = math.tan(math.radians(MAX_PLAUSIBLE_INCIDENCE_DEG))
    for i in prange(n):
        m_all = offsets[i + 1] - offsets[i]
        gx = np.empty(m_all + 1)
        gy = np.empty(m_all + 1)
        gz = np.empty(m_all + 1)
        gr = np.empty(m_all + 1)
        w0 = np.empty(m_all + 1)
        d1 = np.empty(m_all + 1)
        out = np.empty(8)
        res = np.empty(6 * (m_all + 1))
        px, py, pz = points[i, 0] - ox, points[i, 1] - oy, points[i, 2] - oz
        ri = math.sqrt(px * px + py * py + pz * pz)
        out_pos[i, 0], out_pos[i, 1], out_pos[i, 2] = points[i, 0], points[i, 1], points[i, 2]
        out_ok[i] = False
        out_sig[i] = 0.0
        out_nrm[i, 0] = out_nrm[i, 1] = out_nrm[i, 2] = 0.0
        out_off[i] = 0.0
        if ri <= 0.0:
            continue
        ux, uy, uz = px / ri, py / ri, pz / ri
        gx[0], gy[0], gz[0], gr[0], w0[0] = ux, uy, uz, ri, 1.0
        m = 1
        n1 = 0
        for p in range(offsets[i], offsets[i + 1]):
            j = neighbours[p]
            if j == i:
                continue
            qx, qy, qz = points[j, 0] - ox, points[j, 1] - oy, points[j, 2] - oz
            rj = math.sqrt(qx * qx + qy * qy + qz * qz)
            if rj <= 0.0:
                continue
            gx[m], gy[m], gz[m], gr[m] = qx / rj, qy / rj, qz / rj, rj
            dot = min(1.0, (qx * ux + qy * uy + qz * uz) / rj)
            if _plausible_step(abs(rj - ri), ri, dot, slope):
                d1[n1] = abs(rj - ri)
                n1 += 1
            m += 1
        if m < 6 or n1 < 3:
            continue
        # the nearest third of the plausible neighbours plays the role of the 8 pixel ones
        near = np.sort(d1[:n1])
        tau = 3.0 * 2.0 * near[max(2, n1 // 3)] + 1e-4 * ri
        # angular distance stands in for the pixel distance
        ang = np.empty(m)
        for j in range(m):
            ang[j] = 1.0 - (gx[j] * ux + gy[j] * uy + gz[j] * uz)
        scale = max(np.max(ang), 1e-30)
        for j in range(m):
            w0[j] = math.exp(-0.5 * 2.25 * ang[j] / scale)
        support = _prior_weights(ux, uy, uz, ri, gx, gy, gz, gr, w0, m, tau)
        if support < 6:
            continue
        _fit_plane(ox, oy, oz, ux, uy, uz, ri, gx, gy, gz, gr, w0, m, iterations, out, res)
        if out[6] == 0.0:
            continue
        _store_fit(i, out, ox, oy, oz, ux, uy, uz, out_pos, out_nrm, out_off, out_sig, out_ok)


def _empty_fit(points):
    n = len(points)
    return (np.array(points, dtype=np.float64, copy=True), np.zeros((n, 3), np.float32),
            np.zeros(n, np.float64), np.zeros(n, np.float32), np.zeros(n, bool))


def noise_model(ranges: np.ndarray, sigma: np.ndarray, n_bins: int = 24):
    """The station's range noise as a function of range, from the local fits.

    Most windows of a scan lie on one smooth surface, so the median of the fits' robust
    scales in a range bin is the scanner's noise there; windows over an edge or clutter give
    larger scales and drop out of the median. Returns ``(bin_ranges, bin_sigma)`` (b,) for
    ``np.interp`` (non-decreasing in range: noise does not fall with distance).
    """
    ranges = np.asarray(ranges, dtype=np.float64)
    sigma = np.asarray(sigma, dtype=np.float64)
    if len(ranges) == 0:
        return np.array([0.0]), np.array([0.0])
    edges = np.unique(np.quantile(ranges, np.linspace(0.0, 1.0, n_bins + 1)))
    which = np.clip(np.searchsorted(edges, ranges, side="right") - 1, 0, max(len(edges) - 2, 0))
    n_b = max(len(edges) - 1, 1)
    # the points bin by bin from one counting sort (radix on int16), not a mask per bin
    order = np.argsort(which.astype(np.int16), kind="stable")
    bounds = np.concatenate([[0], np.cumsum(np.bincount(which, minlength=n_b))])
    centres, values = [], []
    for b in range(n_b):
        pick = order[bounds[b]:bounds[b + 1]]
        if len(pick) >= 20:
            centres.append(float(np.median(ranges[pick])))
            values.append(float(np.median(sigma[pick])))
    if not centres:
        return np.array([float(np.median(ranges))]), np.array([float(np.median(sigma))])
    return np.array(centres), np.maximum.accumulate(np.array(values))


def _accept(points, origin, fit, max_shift, ranges=None):
    """Keep the fitted positions whose window was one surface and whose move is plausible.

    A fit is trusted when its robust scale is at most ``max_shift`` times the station's noise
    at that range (:func:`noise_model`) and the point moves by at most as much: otherwise the
    window held several surfaces (clutter, a corner of few points) and the point keeps its
    measured range. ``ranges`` (k,): the points' ranges, if known.
    """
    fitted_pos, normals, offsets, sigma, ok = fit
    if ranges is None:
        ranges = np.linalg.norm(points - origin, axis=1)
    if not ok.any():
        return StationFit(np.array(points, copy=True), normals, offsets, sigma, ok,
                          np.zeros(len(points), np.float32))
    at, noise = noise_model(ranges[ok], sigma[ok])
    expected = np.interp(ranges, at, noise)
    shift = np.linalg.norm(fitted_pos - points, axis=1)
    outliers = np.zeros(len(points), bool)
    if max_shift > 0:
        plane_ok = ok & (sigma <= max_shift * expected)
        ok = plane_ok & (shift <= max_shift * expected)
        outliers = plane_ok & ~ok
    positions = np.where(ok[:, None], fitted_pos, points)
    normals[~ok] = 0.0
    sigma = np.where(ok, sigma, 0.0).astype(np.float32)
    offsets[~ok] = 0.0
    return StationFit(positions, normals, offsets, sigma, ok, expected.astype(np.float32), outliers)


def denoise_grid(points: np.ndarray, origin: np.ndarray, image: np.ndarray, *, half: int = 2,
                 iterations: int = 2, wrap: bool = False, max_shift: float = 3.0,
                 block: bool = True) -> StationFit:
    """Denoise a structured station in its range image, along the beams.

    Parameters
    ----------
    points : (k, 3) float
        The station's points, common frame. Not modified.
    origin : (3,) float
        Scanner position, common frame.
    image : (rows, columns) int32
        Point index per grid cell, -1 where there is no return (:func:`range_image`).
    half : int
        Window half-width in pixels (2: a 5 x 5 window). 0 returns the points unchanged.
    iterations : int
        Robust re-weighting steps after the first fit.
    wrap : bool
        The columns cover a full turn: the window wraps from the last column to the first.
    max_shift : float
        A fit is used only where its robust scale and the point's move along the beam are at
        most this many times the station's noise at that range (:func:`noise_model`); 0 takes
        every fit.
    block : bool
        Fit the windows that are one surface by one plain least-squares plane from running
        sums (:func:`_block_fits`, O(1) per point) and only the rest robustly; False fits
        every window robustly.

    Returns
    -------
    StationFit
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    image = np.ascontiguousarray(image, dtype=np.int32)
    origin = np.ascontiguousarray(origin, dtype=np.float64).reshape(3)
    fit = _empty_fit(points)
    if half > 0 and len(points):
        beams = _unit_beams(points, origin)
        todo = np.ones(len(points), bool)
        if block and len(points) >= 16 * BLOCK_SAMPLE:
            # the station's noise from the robust fits of a sample of the points: the block
            # fits' own scatter is no measure of it where clutter fills a range (300 k demo:
            # the seats made the median scatter 27 mm from 7 m on, 7 mm robust)
            sample = _noise_sample(points)
            _denoise_image(image, points, beams, origin, int(half), int(iterations), bool(wrap), sample, *fit)
            ranges = beams[:, 3]
            known = sample & fit[4]
            if known.sum() >= 20:
                at, noise = noise_model(ranges[known], fit[3][known])
                fast = _block_accept(points, origin, image, int(half), bool(wrap), fit, beams,
                                     np.interp(ranges, at, noise), ~sample)
                todo = ~sample & ~fast
            else:
                todo = ~sample
        _denoise_image(image, points, beams, origin, int(half), int(iterations), bool(wrap), todo, *fit)
        return _accept(points, origin, fit, max_shift, np.ascontiguousarray(beams[:, 3]))
    return _accept(points, origin, fit, max_shift)


def _noise_sample(points: np.ndarray) -> np.ndarray:
    """(k,) bool: one point in about :data:`BLOCK_SAMPLE`, chosen by a hash of its coordinates'
    bits, not its index, so the same points are chosen in any part of the station: a tile of a
    tiled job (a cropped range image) then fits them as the whole station does. By index, a
    tile's sample differed from the station's, the sampled points (always fitted robustly) and
    the noise model with it, and a tiled mesh shared only 95 % of its triangles with the
    in-memory one (tests/core/test_tiles.py)."""
    bits = np.ascontiguousarray(points, dtype=np.float64).view(np.uint64)
    h = bits[:, 0] * np.uint64(0x9E3779B97F4A7C15) ^ bits[:, 1] * np.uint64(0xC2B2AE3D27D4EB4F) \
        ^ bits[:, 2] * np.uint64(0x165667B19E3779F9)
    h ^= h >> np.uint64(29)
    h *= np.uint64(0xBF58476D1CE4E5B9)
    h ^= h >> np.uint64(32)
    return (h % np.uint64(BLOCK_SAMPLE)) == 0


def _block_accept(points, origin, image, half, wrap, fit, beams, expected, wanted):
    """Give the windows that are one surface their block fit (:func:`_block_fits`).

    A full window whose plain least-squares plane leaves a scatter within ``BLOCK_SCATTER``
    times the station's noise at its range (:func:`noise_model` of the block fits' scatters)
    holds no edge, depth jump or outlier worth down-weighting, and there the robust fit would
    find the same plane; its plane, range and scatter are written into ``fit`` (the tuple of
    :func:`_empty_fit`) for the ``wanted`` (k,) points. ``beams`` (k, 4): unit beams and ranges
    (:func:`_unit_beams`); ``expected`` (k,): the station's noise at each point's range.
    Returns (k,) bool: the points so fitted.
    """
    k = len(points)
    g = np.empty((k, 3))
    rn = np.zeros(k)
    sig = np.zeros(k)
    n = np.zeros(k, np.int64)
    _block_fits(image, points, origin, half, wrap, BLOCK_TILE, g, rn, sig, n)
    ranges = beams[:, 3]
    have = wanted & (n >= BLOCK_FILL * (2 * half + 1) ** 2) & (rn > 0) & (ranges > 0)
    if not have.any():
        return have
    sig = np.maximum(sig, 1e-6 * ranges)
    gn = np.sqrt(np.einsum("ij,ij->i", g, g))
    u = beams[:, :3]
    cos = np.einsum("ij,ij->i", g, u) / np.where(gn > 0, gn, 1.0)
    fast = (have & (sig <= BLOCK_SCATTER * expected)
            & (cos >= math.cos(math.radians(MAX_FIT_INCIDENCE_DEG)))
            & (np.abs(ranges - rn) <= TUKEY_C * sig))
    out_pos, out_nrm, out_off, out_sig, out_ok = fit
    idx = np.flatnonzero(fast)
    out_pos[idx] = origin + rn[idx, None] * u[idx]
    nrm = -g[idx] / gn[idx, None]
    out_nrm[idx] = nrm
    out_off[idx] = nrm @ origin - 1.0 / gn[idx]
    out_sig[idx] = sig[idx]
    out_ok[idx] = True
    return fast


def denoise_points(points: np.ndarray, origin: np.ndarray, offsets: np.ndarray,
                   neighbours: np.ndarray, *, iterations: int = 2,
                   max_shift: float = 3.0) -> StationFit:
    """Denoise an unstructured station along its beams from given neighbourhoods.

    Parameters
    ----------
    points : (k, 3) float
        The station's points, common frame. Not modified.
    origin : (3,) float
        Scanner position.
    offsets, neighbours : (k + 1,) int64, (q,) int32
        CSR neighbour lists (e.g. the k nearest points): neighbours of point i are
        ``neighbours[offsets[i]:offsets[i + 1]]`` (i itself may be among them).
    iterations, max_shift :
        As in :func:`denoise_grid`.

    Returns
    -------
    StationFit
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    origin = np.ascontiguousarray(origin, dtype=np.float64).reshape(3)
    offsets = np.ascontiguousarray(offsets, dtype=np.int64)
    neighbours = np.ascontiguousarray(neighbours, dtype=np.int64)
    if len(offsets) != len(points) + 1:
        raise ValueError(f"offsets has {len(offsets)} entries for {len(points)} points")
    fit = _empty_fit(points)
    if len(points):
        _denoise_lists(offsets, neighbours, points, origin, int(iterations), *fit)
    return _accept(points, origin, fit, max_shift)


def neighbour_lists(points: np.ndarray, k: int = 16, radius: float | None = None):
    """The ``k`` nearest points of every point (itself included) as CSR lists for :func:`denoise_points`.

    Parameters
    ----------
    points : (n, 3) float, n >= 1
    k : int >= 1
    radius : float, optional
        Neighbours farther than this are left out (default: 4 median nearest-neighbour
        spacings, :func:`addon.core.spacing.nearest_neighbour_spacing`), so a lone point gets a
        short list rather than a far one.

    Returns
    -------
    offsets : (n + 1,) int64, neighbours : (q,) int64
        Neighbours of point ``i``: ``neighbours[offsets[i]:offsets[i + 1]]``, nearest first.
    """
    from .spacing import nearest_neighbour_spacing
    from .spatial_grid import _knn_kernel, build_point_index

    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        return np.zeros(1, np.int64), np.zeros(0, np.int64)
    if radius is None:
        radius = 4.0 * nearest_neighbour_spacing(points)
    if not radius > 0:
        radius = 1.0
    index = build_point_index(points, float(radius))
    grid = index.grid
    reach = max(1, int(np.ceil(radius / grid.cell)))
    table = _knn_kernel(index.sorted_points, grid.cell_start, grid.cell_items.astype(np.int64),
                        np.asarray(grid.lo, np.float64), float(grid.cell),
                        np.asarray(grid.dims, np.int64), int(k), float(radius) ** 2, reach)
    have = table >= 0
    offsets = np.concatenate([[0], np.cumsum(have.sum(axis=1))]).astype(np.int64)
    return offsets, table[have]

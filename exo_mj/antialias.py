"""Post-process edge anti-aliasing of a rendered RGB image: FXAA (Lottes 2011), compiled with numba.

With software OpenGL (Mesa's llvmpipe, the only renderer on a machine without a GPU) MuJoCo's 4x multisampled
image costs about 2.5x a frame drawn with one sample per pixel (benchmarks/README.md, "Video and demo (session
6)"). FXAA smooths the one-sample image's jagged edges afterwards from its colours alone, in ~1/10 of a frame's
time: it finds pixels whose luma contrast with their 4 neighbours is high, decides whether the edge through the
pixel runs along x or y, follows it in both directions to its ends and blends the pixel with its neighbour across
the edge by how far the pixel sits from the edge's middle (the coverage an edge of that length would give it),
or by its contrast to a 3 x 3 low-pass where that is larger (sub-pixel aliasing). The algorithm and its three
constants are those of NVIDIA's FXAA 3.11 "quality" pass (docs/sources.md, "Video anti-aliasing"); the search
walks unit steps (the header's "extreme" presets) on whole pixels, so each sample is the exact mean of two pixels
and no texture filtering is needed.

Deterministic: the same image in gives the same bytes out (no threads, no fast-math).
"""

import numpy as np
from numba import njit

#: the video's anti-aliasing methods (``video.antialias``, :func:`exo_mj.render.render_run`): this module's FXAA,
#: MuJoCo's multisampling, none
METHODS = ("fxaa", "msaa", "none")
#: FXAA 3.11 ``fxaaQualityEdgeThreshold``: least local contrast, relative to the local maximum luma, that is
#: treated as an edge (the header's "high quality" 0.125; its default 0.166 leaves more edges jagged)
EDGE_THRESHOLD = 0.125
#: ``fxaaQualityEdgeThresholdMin``: least absolute contrast (the header's "high quality" 0.0625; default 0.0833)
EDGE_THRESHOLD_MIN = 0.0625
#: ``fxaaQualitySubpix``: amount of sub-pixel aliasing removal (the header's default 0.75; 1 is softer)
SUBPIX = 0.75
#: pixels followed along an edge in each direction (unit steps)
SEARCH_STEPS = 12


def fxaa(image, out=None, luma=None):
    """FXAA of an RGB image.

    Args:
        image: uint8, shape (h, w, 3), C-contiguous.
        out: optional uint8 array of the same shape for the result (not ``image``: the filter reads neighbours).
        luma: optional float32 scratch array, shape (h, w).

    Returns:
        ``out``: the anti-aliased image. Pixels off edges and the one-pixel border are copied unchanged.
    """
    image = np.ascontiguousarray(image)
    if out is None:
        out = np.empty_like(image)
    if luma is None:
        luma = np.empty(image.shape[:2], np.float32)
    _fxaa(image, out, luma, EDGE_THRESHOLD, EDGE_THRESHOLD_MIN, SUBPIX, SEARCH_STEPS)
    return out


@njit(cache=True)
def _fxaa(img, out, luma, edge_threshold, edge_threshold_min, subpix, steps):
    """The filter: ``out`` from ``img`` (uint8 (h, w, 3)); ``luma`` (float32 (h, w)) is overwritten."""
    h, w = luma.shape
    # perceptual luma of the gamma-encoded colours (ITU-R BT.601 weights), 0..1
    for y in range(h):
        for x in range(w):
            luma[y, x] = np.float32((0.299 * img[y, x, 0] + 0.587 * img[y, x, 1] + 0.114 * img[y, x, 2]) / 255.0)
    out[:] = img
    for y in range(1, h - 1):
        for x in range(1, w - 1):
            m = luma[y, x]
            n = luma[y - 1, x]
            s = luma[y + 1, x]
            e = luma[y, x + 1]
            wl = luma[y, x - 1]
            hi = max(max(max(n, s), max(e, wl)), m)
            lo = min(min(min(n, s), min(e, wl)), m)
            rng = hi - lo
            if rng < max(edge_threshold_min, hi * edge_threshold):
                continue  # no edge: the copy stands
            nw = luma[y - 1, x - 1]
            ne = luma[y - 1, x + 1]
            sw = luma[y + 1, x - 1]
            se = luma[y + 1, x + 1]
            # second differences across y (a horizontal edge) against across x (a vertical one), weights 1 2 1
            edge_h = abs(nw + sw - 2.0 * wl) + 2.0 * abs(n + s - 2.0 * m) + abs(ne + se - 2.0 * e)
            edge_v = abs(nw + ne - 2.0 * n) + 2.0 * abs(wl + e - 2.0 * m) + abs(sw + se - 2.0 * s)
            horz = edge_h >= edge_v
            # sub-pixel aliasing: the pixel's contrast to the 3 x 3 low-pass, smoothstepped and squared
            lowpass = (2.0 * (n + s + e + wl) + (nw + ne + sw + se)) / 12.0
            sub_c = min(1.0, abs(lowpass - m) / rng)
            sub_f = (3.0 - 2.0 * sub_c) * sub_c * sub_c
            sub_h = sub_f * sub_f * subpix
            # the neighbour across the edge: the one of the pair (n, s) or (w, e) with the larger gradient
            l1, l2 = (n, s) if horz else (wl, e)
            g1 = abs(l1 - m)
            g2 = abs(l2 - m)
            if g1 >= g2:
                side, l_pair, grad = -1, l1, g1
            else:
                side, l_pair, grad = 1, l2, g2
            l_avg = 0.5 * (m + l_pair)  # the edge's luma: the mean of the pixel pair on its two sides
            grad_scaled = 0.25 * grad
            m_below = m < l_avg
            qy = y + side if horz else y  # the pair's other pixel
            qx = x if horz else x + side
            # walk along the edge on the pair's mean luma until it leaves the edge's by a quarter of the gradient
            dn, end_n = _walk(luma, y, x, qy, qx, horz, -1, steps, l_avg, grad_scaled)
            dp, end_p = _walk(luma, y, x, qy, qx, horz, 1, steps, l_avg, grad_scaled)
            # blend by the distance to the nearer end: 1/2 at an end, 0 in the middle of the span, but only where
            # the end's luma lies on the other side of the edge's than the pixel's (the edge ends, it does not turn)
            if dn < dp:
                good, dist = (end_n < 0.0) != m_below, dn
            else:
                good, dist = (end_p < 0.0) != m_below, dp
            off = 0.5 - dist / (dn + dp) if good and dn + dp > 0 else 0.0
            off = max(off, sub_h)
            for c in range(3):
                v = (1.0 - off) * img[y, x, c] + off * img[qy, qx, c]
                out[y, x, c] = np.uint8(min(255.0, v + 0.5))


@njit(cache=True)
def _walk(luma, y, x, qy, qx, horz, direction, steps, l_avg, grad_scaled):
    """Follow an edge from pixel (y, x), whose pair across it is (qy, qx), by unit steps in ``direction`` (-1, +1)
    along x (``horz``) or y. Returns (steps taken, the pair's mean luma there minus ``l_avg``)."""
    h, w = luma.shape
    taken, end = 0, 0.0
    for k in range(1, steps + 1):
        if horz:
            xx = x + direction * k
            if xx < 0 or xx >= w:
                break
            v = 0.5 * (luma[y, xx] + luma[qy, xx])
        else:
            yy = y + direction * k
            if yy < 0 or yy >= h:
                break
            v = 0.5 * (luma[yy, x] + luma[yy, qx])
        taken, end = k, v - l_avg
        if abs(end) >= grad_scaled:
            break
    return taken, end

"""The per-ping FLS front end (issue 19): a `SonarImage` -> returns per beam -> elevation arcs.

An FLS pixel knows range and azimuth, not elevation: a return at range r in beam b lies somewhere
on the arc of radius r that spans the vertical aperture. Per ping:

1. normalise: intensities to [0, 1] by the type's full scale, then by the ping's
   `norm_percentile` (so gain and source level do not move the threshold);
2. smooth along range (`smooth_bins`) against speckle, then a cell-averaging CFAR along each
   beam (training `cfar_train_m`, guard `cfar_guard_m` each side): a pixel is detected when it is
   above `cfar_scale` x its neighbourhood mean, above `min_intensity` and above `min_snr` x the
   ping's background level - a threshold that follows the range-dependent background
   (spreading loss, TVG, seabed reverberation) and ignores the water column's speckle;
3. near-field suppression: nothing nearer than `near_field_m` (transducer ringing);
4. returns: the leading edge of each run of detections, nearest first, up to `max_returns` per
   beam; a later return must lie `return_gap_m` beyond the previous one, reach
   `secondary_fraction` of the first return's peak, and not sit at twice the range of a kept
   return (a surface/seabed multipath ghost);
5. arcs: each return becomes `arc_samples` points across the aperture, each of weight
   1 / arc_samples, so an arc counts as one hit. The aperture is ping_info.tx_beamwidths when
   logged (and `aperture_from_message`), else `elevation_aperture_deg`;
6. free space: the map carves the space in front of each arc sample along its ray; with
   `free_no_return`, a usable beam without any return gives the same `arc_samples` rays across
   its aperture, free only, up to the image's last range bin (weights 1 / arc_samples).

The fan plane is the plane of the beam directions (its normal by SVD); elevation turns a beam
direction towards that normal, so the message's own axis convention (REP-103 or NED) holds."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d

from hfrecon.io.fls_stats import FrontEndStats
from hfrecon.io.messages import IMAGE
from hfrecon.io.pointcloud2 import CloudMsg
from hfrecon.io.sonar_image import SonarImage
from hfrecon.io.tf import MAX_ABS_COORD
from hfrecon.types import Frame, FreeRays

Fan = tuple[np.ndarray, np.ndarray, np.ndarray]  # unit directions, elevation axes, usable


@dataclass(frozen=True)
class ArcCloud(CloudMsg):
    """A ping's arcs as a weighted cloud: (N, 3) float64 points in frame_id, (N,) weights; `free`:
    the free-only rays of its beams without a return (None: not asked for)."""

    weights: np.ndarray
    free: FreeRays | None = None


@dataclass(frozen=True)
class Returns:
    """One ping's returns: beam index (K,), range (K,) m and peak normalised intensity (K,)."""

    beam: np.ndarray
    range: np.ndarray
    peak: np.ndarray


class FlsFrontEnd:
    """SonarImage -> Returns -> ArcCloud; see the module docstring."""

    def __init__(
        self,
        *,
        aperture_from_message: bool,
        elevation_aperture_deg: float,
        arc_samples: int,
        smooth_bins: int,
        max_returns: int,
        cfar_train_m: float,
        cfar_guard_m: float,
        cfar_scale: float,
        min_intensity: float,
        norm_percentile: float,
        min_snr: float,
        near_field_m: float,
        return_gap_m: float,
        secondary_fraction: float,
        free_no_return: bool,
    ) -> None:
        self.aperture_from_message = bool(aperture_from_message)
        self.aperture = float(np.radians(elevation_aperture_deg))
        self.arc_samples = int(arc_samples)
        self.smooth_bins = int(smooth_bins)
        self.max_returns = int(max_returns)
        self.cfar_train_m, self.cfar_guard_m = float(cfar_train_m), float(cfar_guard_m)
        self.cfar_scale, self.min_intensity = float(cfar_scale), float(min_intensity)
        self.norm_percentile, self.min_snr = float(norm_percentile), float(min_snr)
        self.near_field_m, self.return_gap_m = float(near_field_m), float(return_gap_m)
        self.secondary_fraction = float(secondary_fraction)
        self.free_no_return = bool(free_no_return)
        self.stats = FrontEndStats()
        self._fan: tuple[bytes, Fan] | None = None  # the last ping's fan, by its directions

    @classmethod
    def from_config(cls, cfg) -> FlsFrontEnd:
        """Build from the `sonar` section of the pipeline config."""
        return cls(
            aperture_from_message=cfg.aperture_from_message,
            elevation_aperture_deg=cfg.elevation_aperture_deg,
            arc_samples=cfg.arc_samples,
            smooth_bins=cfg.smooth_bins,
            max_returns=cfg.max_returns,
            cfar_train_m=cfg.cfar_train_m,
            cfar_guard_m=cfg.cfar_guard_m,
            cfar_scale=cfg.cfar_scale,
            min_intensity=cfg.min_intensity,
            norm_percentile=cfg.norm_percentile,
            min_snr=cfg.min_snr,
            near_field_m=cfg.near_field_m,
            return_gap_m=cfg.return_gap_m,
            secondary_fraction=cfg.secondary_fraction,
            free_no_return=cfg.free_no_return,
        )

    # ---- detection ----

    def detect(self, img: SonarImage) -> Returns:
        """The returns of one ping (see the module docstring, steps 1-4)."""
        img_i = img.normalised()
        r = img.ranges
        scale, background = _levels(img_i, self.norm_percentile)
        if not scale > 0:
            return Returns(np.empty(0, np.int64), np.empty(0), np.empty(0))
        img_i *= np.float32(1.0 / scale)
        # bins nearer than the near field, and ranges no sonar reaches (NaN, inf, beyond the
        # frame source's coordinate bound), never hold a return
        near = ~(np.isfinite(r) & (r >= self.near_field_m) & (r <= MAX_ABS_COORD))
        floor = max(self.min_intensity, self.min_snr * background / scale)
        close = r < self.near_field_m  # ringing: beams with a pixel there above the floor
        if close.any():
            self.stats.near_field_beams += int((img_i[close] > floor).any(axis=0).sum())
        img_i[near] = 0.0  # before smoothing, so ringing cannot leak past near_field_m
        step = _bin_step(r)
        if self.smooth_bins > 1:
            img_i = uniform_filter1d(img_i, self.smooth_bins, axis=0, mode="nearest")
        noise = _cfar_mean(
            img_i, int(round(self.cfar_train_m / step)), int(self.cfar_guard_m / step)
        )
        det = (img_i > self.cfar_scale * noise) & (img_i > floor)
        det[near] = False
        start = det.copy()
        start[1:] &= ~det[:-1]  # leading edges: a detection whose nearer bin was not one
        gap = max(int(round(self.return_gap_m / step)), 1)
        if self.max_returns == 1:
            beam = np.nonzero(start.any(axis=0))[0]
            k = np.argmax(start[:, beam], axis=0)
            peak = _peaks(img_i, k, beam, gap)
            return Returns(beam, r[k].astype(np.float64), peak.astype(np.float64))
        b_idx, k_idx = np.nonzero(start.T)  # sorted by beam, then range
        return self._several(b_idx, k_idx, _peaks(img_i, k_idx, b_idx, gap), r)

    def _several(
        self, b_idx: np.ndarray, k_idx: np.ndarray, peaks: np.ndarray, r: np.ndarray
    ) -> Returns:
        out_b: list[int] = []
        out_k: list[int] = []
        beam, kept, first, last = -1, 0, 0.0, -np.inf
        ranges: list[float] = []
        for b, k, p in zip(b_idx.tolist(), k_idx.tolist(), peaks.tolist(), strict=True):
            if b != beam:
                beam, kept, first, last, ranges = b, 0, p, -np.inf, []
            if kept >= self.max_returns:
                continue
            rk = float(r[k])
            if kept and (rk < last + self.return_gap_m or p < self.secondary_fraction * first):
                self.stats.weak_secondary += 1
                continue
            if any(abs(rk - 2 * q) < self.return_gap_m for q in ranges):
                self.stats.ghosts += 1
                continue
            out_b.append(b)
            out_k.append(k)
            ranges.append(rk)
            kept, last = kept + 1, rk
        bi, ki = np.asarray(out_b, np.int64), np.asarray(out_k, np.int64)
        keep = np.isin(b_idx * len(r) + k_idx, bi * len(r) + ki)
        return Returns(bi, r[ki].astype(np.float64), peaks[keep].astype(np.float64))

    # ---- arcs ----

    def apertures(self, img: SonarImage) -> np.ndarray:
        """Vertical aperture of each beam, radians (B,)."""
        tx = img.tx_beamwidths
        ok = self.aperture_from_message and len(tx) in (1, img.beams)
        if ok and np.all(np.isfinite(tx)) and np.all((tx > 0) & (tx < np.pi)):
            return np.broadcast_to(tx, (img.beams,)).astype(np.float64)
        return np.full(img.beams, self.aperture)

    def arcs(self, img: SonarImage) -> ArcCloud:
        """The ping's returns as weighted arc samples in the sensor frame."""
        st = self.stats
        st.pings += 1
        d, n, good = self._fan_axes(img.directions)
        ret = self.detect(img)
        keep = good[ret.beam]
        beam, rng = ret.beam[keep], ret.range[keep]
        st.returns += len(beam)
        st.empty_pings += len(beam) == 0
        ap = self.apertures(img)
        st.apertures.add(round(float(np.degrees(ap.mean())), 3))
        m = self.arc_samples
        u = (np.arange(m) + 0.5) / m - 0.5  # (M,) stratified across the aperture
        t = ap[beam][:, None] * u[None, :]  # (K, M) elevation of each sample
        dirs = np.cos(t)[..., None] * d[beam][:, None, :] + np.sin(t)[..., None] * n[beam][:, None]
        pts = (dirs * rng[:, None, None]).reshape(-1, 3)
        w = np.full(len(pts), 1.0 / m)
        silent = good.copy()
        silent[beam] = False  # usable beams without a return
        st.no_return_beams += int(silent.sum())
        free = self._free(img, d, n, ap, np.nonzero(silent)[0], u) if self.free_no_return else None
        return ArcCloud(img.stamp_ns, img.frame_id, pts, w, free)

    def _free(self, img, d, n, ap, beams: np.ndarray, u: np.ndarray) -> FreeRays:
        """Free-only rays of `beams` across their apertures, to the image's last usable bin."""
        r = img.ranges[np.isfinite(img.ranges) & (img.ranges <= MAX_ABS_COORD)]
        far = float(r.max()) if len(r) else 0.0
        if not far > self.near_field_m:
            beams = beams[:0]
        t = ap[beams][:, None] * u[None, :]
        dirs = np.cos(t)[..., None] * d[beams][:, None] + np.sin(t)[..., None] * n[beams][:, None]
        ends = (dirs * far).reshape(-1, 3)
        self.stats.free_rays += len(ends)
        return FreeRays(ends, np.full(len(ends), 1.0 / len(u)))

    def _fan_axes(self, directions: np.ndarray) -> Fan:
        """Unit beam directions (B, 3), the unit elevation axis of each (B, 3), usable (B,)."""
        key = directions.tobytes()
        cached = self._fan
        if cached is None or cached[0] != key:
            cached = self._fan = (key, _fan(directions))
        d, n, good = cached[1]
        self.stats.bad_beams += int((~good).sum())
        return d, n, good


def _fan(directions: np.ndarray) -> Fan:
    norm = np.linalg.norm(directions, axis=1)
    good = np.isfinite(norm) & (norm > 1e-9)
    d = np.zeros_like(directions)
    d[good] = directions[good] / norm[good, None]
    normal = np.array([0.0, 0.0, 1.0])  # one beam, or beams on a line: REP-103 up
    if good.sum() >= 2:
        _, s, vt = np.linalg.svd(d[good], full_matrices=False)
        if s[1] > 1e-6 * s[0]:
            normal = vt[-1] * (1.0 if vt[-1][np.argmax(np.abs(vt[-1]))] > 0 else -1.0)
    # the elevation axis of each beam: the normal with the beam's own component removed
    n = normal[None, :] - (d @ normal)[:, None] * d
    nn = np.linalg.norm(n, axis=1)
    good &= nn > 1e-6
    n[good] /= nn[good, None]
    return d, n, good


def _levels(img: np.ndarray, percentile: float) -> tuple[float, float]:
    """(full scale, background) of a ping, from one partition of its pixels: the value at
    `percentile`, and the mean of the darker 90 % (noise and reverberation, which the few
    bright returns of a ping do not move)."""
    flat = img.reshape(-1)
    n = len(flat)
    if n == 0:
        return 0.0, 0.0
    k_top = min(int(round(percentile / 100 * (n - 1))), n - 1)
    k_bg = max(int(0.9 * n), 1)
    part = np.partition(flat, sorted({k_bg - 1, k_top}))
    return float(part[k_top]), float(part[:k_bg].mean(dtype=np.float64))


def _peaks(img: np.ndarray, k: np.ndarray, b: np.ndarray, gap: int) -> np.ndarray:
    """The peak of each return: the brightest pixel within one gap beyond its leading edge."""
    rows = np.minimum(k[:, None] + np.arange(gap)[None, :], img.shape[0] - 1)
    return img[rows, b[:, None]].max(axis=1) if len(k) else np.empty(0, img.dtype)


def _bin_step(r: np.ndarray) -> float:
    """The typical range-bin spacing, m (bins may be uneven)."""
    if len(r) < 2:
        return 1.0
    dr = np.abs(np.diff(r))
    dr = dr[np.isfinite(dr) & (dr > 0)]
    return float(np.median(dr)) if len(dr) else 1.0


def _cfar_mean(img: np.ndarray, train: int, guard: int) -> np.ndarray:
    """Cell-averaging CFAR: the mean of `train` cells each side beyond `guard` cells, (R, B),
    as the difference of two running means (the ends of a beam repeat its last cell)."""
    train = max(train, 1)
    outer, inner = 2 * (guard + train) + 1, 2 * guard + 1
    s_out = uniform_filter1d(img, outer, axis=0, mode="nearest") * np.float32(outer)
    s_in = uniform_filter1d(img, inner, axis=0, mode="nearest") * np.float32(inner)
    return (s_out - s_in) * np.float32(1.0 / (2 * train))


def frame_of(stamp_ns: int, T_world_sensor: np.ndarray, cloud) -> Frame:
    """The Frame of a posed cloud or ping (an FLS ping's arc weights and free rays with it)."""
    weights, free = getattr(cloud, "weights", None), getattr(cloud, "free", None)
    return Frame(stamp_ns, T_world_sensor, cloud.points, weights, free)


def front_end_for(codec, sonar):
    """The FLS front end when the measurements are images (config `sonar`, None: defaults)."""
    if codec.kind != IMAGE:
        return None
    if sonar is None:
        from hfrecon.config import SonarConfig

        sonar = SonarConfig()
    return FlsFrontEnd.from_config(sonar)

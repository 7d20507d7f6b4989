"""Forward-looking-sonar images of a simulated dive (issue 19), beside its point clouds: what an
Oculus/Gemini driver publishes as `marine_acoustic_msgs/msg/ProjectedSonarImage`.

Per ping every beam is sampled by `elevation_rays` x `azimuth_rays` rays over its share of the
azimuth aperture and the whole elevation aperture (the same ray caster as the clouds, so the
same first hits and occlusion). Each hit adds backscatter to the range bin of its range:
reflectivity (target / seabed) x cos^2(incidence) x the vertical beam pattern (-3 dB at the
aperture edges) x a residual range loss after TVG, spread over the range extent of the ray's
footprint (wide at grazing incidence, so a seabed fills the image). The image is then blurred by
the pulse
length along range and by side lobes across beams, gets a weak multipath ghost at twice the range
of each return, multiplicative speckle (gamma, `speckle_looks` looks) and an additive noise floor,
and is scaled, compressed (a power law, as drivers' 8-bit output) and quantised."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import convolve1d, gaussian_filter1d

from hfrecon.sim.sonar import SEABED_ID, TARGET_ID, SonarModel, SonarSimulator, directions

PIXEL_TYPES = ("uint8", "uint16", "float32")


@dataclass(frozen=True)
class ImageModel:
    """How the images are formed and stored (lengths in metres)."""

    range_resolution: float = 0.05
    pixel_type: str = "uint8"
    elevation_rays: int = 24
    azimuth_rays: int = 2
    target_reflectivity: float = 1.0
    seabed_reflectivity: float = 0.35
    range_loss: float = 0.5  # share of the intensity lost from zero to max range after TVG
    pulse_bins: float = 1.0  # Gaussian std of the pulse along range, bins
    side_lobe: float = 0.04  # share leaking into each neighbouring beam
    multipath: float = 0.06  # ghost at twice the range, share of the return
    speckle_looks: float = 2.0
    noise_floor: float = 0.01  # mean of the additive noise, share of full scale
    gain: float = 0.6  # full scale = 1 / gain of the brightest expected return
    compression: float = 1.0  # pixel = intensity ** compression (< 1: a log-like 8-bit output)


@dataclass(frozen=True)
class Image:
    """One ping's image: (R, B) pixels of `ImageModel.pixel_type`, beam directions (B, 3),
    range-bin centres (R,), vertical and horizontal beam widths (B,), radians."""

    pixels: np.ndarray
    directions: np.ndarray
    ranges: np.ndarray
    tx_beamwidths: np.ndarray
    rx_beamwidths: np.ndarray


class FlsImager:
    """Images of a scene from the ray caster of the cloud simulator."""

    def __init__(self, sim: SonarSimulator, image: ImageModel):
        if image.pixel_type not in PIXEL_TYPES:
            raise ValueError(f"pixel type {image.pixel_type!r}: one of {', '.join(PIXEL_TYPES)}")
        self.sim = sim
        self.m: SonarModel = sim.model
        self.image = image
        m = self.m
        self.ranges = np.arange(m.min_range, m.max_range, image.range_resolution) + (
            image.range_resolution / 2
        )
        az = m.beam_azimuths()
        self.directions = directions(az, np.zeros_like(az))

    def ping(self, T_world_sensor: np.ndarray, rng: np.random.Generator) -> Image:
        """The image of one ping from the sensor pose (true pose: the sonar sees the world)."""
        m, im = self.m, self.image
        B, E, A = m.beams, im.elevation_rays, im.azimuth_rays
        width = m.azimuth_fov / B
        az = np.repeat(m.beam_azimuths(), E * A) + width * (
            np.tile(np.repeat((np.arange(A) + 0.5) / A - 0.5, E), B)
        )
        k = np.tile(np.arange(E), A * B)
        el = -m.elevation_fov / 2 + (k + rng.random(len(k))) * m.elevation_fov / E
        beam = np.repeat(np.arange(B), E * A)
        t, kinds, normals, d_world = self.sim.cast(T_world_sensor, directions(az, el))
        ok = np.isfinite(t) & (t >= m.min_range) & (t < m.max_range)
        t, kinds, el, beam = t[ok], kinds[ok], el[ok], beam[ok]
        cos_inc = np.abs(np.einsum("ij,ij->i", normals[ok], d_world[ok]))
        refl = np.where(kinds == TARGET_ID, im.target_reflectivity, 0.0)
        refl = np.where(kinds == SEABED_ID, im.seabed_reflectivity, refl)
        pattern = np.exp(-np.log(2.0) * (2 * el / m.elevation_fov) ** 2)  # -3 dB at the edges
        value = refl * cos_inc**2 * pattern * (1 - im.range_loss * t / m.max_range) / (E * A)
        value *= E / 4  # a surface facing the sonar spans ~4 bins
        R = len(self.ranges)
        bins = np.minimum(((t - m.min_range) / im.range_resolution).astype(np.int64), R - 1)
        # a ray stands for its elevation slice: on a surface seen at incidence i the slice's
        # footprint spans r * d_el * tan(i) in range, and its echo is spread over those bins
        # (a seabed at grazing incidence fills the image; a face turned to the sonar is a line)
        tan_inc = np.sqrt(np.maximum(1.0 - cos_inc**2, 0.0)) / np.maximum(cos_inc, 1e-3)
        span = t * (m.elevation_fov / E) * tan_inc / im.range_resolution
        n = np.clip(np.rint(span).astype(np.int64), 1, 200)
        diff = np.zeros((R + 1, B))
        np.add.at(diff, (bins, beam), value / n)
        np.add.at(diff, (np.minimum(bins + n, R), beam), -value / n)
        img = np.cumsum(diff, axis=0)[:R]
        ghost = 2 * bins + int(round(m.min_range / im.range_resolution))  # bin of range 2t
        g = ghost < R
        np.add.at(img, (ghost[g], beam[g]), im.multipath * value[g] * E / 4)
        if im.pulse_bins > 0:
            img = gaussian_filter1d(img, im.pulse_bins, axis=0, mode="constant")
        if im.side_lobe > 0:
            kern = np.array([im.side_lobe, 1.0, im.side_lobe])
            img = convolve1d(img, kern, axis=1, mode="constant")
        looks = im.speckle_looks
        img = img * rng.gamma(looks, 1.0 / looks, img.shape)
        img = img + rng.exponential(im.noise_floor, img.shape)
        img = np.clip(img * im.gain, 0.0, 1.0) ** im.compression
        tx = np.full(B, m.elevation_fov)
        rx = np.full(B, width)
        return Image(_quantise(img, im.pixel_type), self.directions, self.ranges, tx, rx)


def _quantise(img: np.ndarray, pixel_type: str) -> np.ndarray:
    if pixel_type == "float32":
        return img.astype(np.float32)
    top = np.iinfo(np.dtype(pixel_type)).max
    return np.rint(img * top).astype(pixel_type)

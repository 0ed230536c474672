"""Lens distortion in OpenCV's models, names and conventions, so that `cv2.projectPoints` and
`cv2.undistortPoints` (or `cv2.fisheye.*`) read camera.json's coefficients unchanged.

  opencv:  k1 k2 p1 p2 [k3 [k4 k5 k6]]   (radial rational + tangential)
  fisheye: k1 k2 k3 k4                    (equidistant: theta_d = theta (1 + k1 theta^2 + ...))

Both directions are written with arithmetic only (and atan/tan through `ops`), so one
implementation runs on numpy arrays (projection, ground-truth ray directions) and on Dr.Jit
arrays (the path tracer's sensor, flow's projection): RGB rays and ground-truth rays leave
through the same pixel -> ray mapping.
"""
from dataclasses import dataclass

import numpy as np

from scenes.errors import InputError

MODELS = {"opencv": (4, 5, 8), "fisheye": (4,)}  # allowed coefficient counts
NEWTON_STEPS = 8  # undistortion: quadratic convergence, float64 exact after ~5 for real lenses


class NumpyOps:
    atan = staticmethod(np.arctan)
    tan = staticmethod(np.tan)
    sqrt = staticmethod(np.sqrt)
    select = staticmethod(np.where)


def drjit_ops():
    import drjit as dr

    class DrJitOps:
        atan = staticmethod(dr.atan)
        tan = staticmethod(dr.tan)
        sqrt = staticmethod(dr.sqrt)
        select = staticmethod(dr.select)
    return DrJitOps


@dataclass(frozen=True)
class Distortion:
    model: str      # "opencv" | "fisheye"
    coeffs: tuple   # OpenCV's order (module docstring)

    def __post_init__(self):
        if self.model not in MODELS:
            raise ValueError(f"unknown distortion model '{self.model}' (choose from {', '.join(MODELS)})")
        if len(self.coeffs) not in MODELS[self.model]:
            counts = " or ".join(str(n) for n in MODELS[self.model])
            raise ValueError(f"the {self.model} model takes {counts} coefficients, got {len(self.coeffs)}")
        if not all(np.isfinite(c) for c in self.coeffs):
            raise ValueError("distortion coefficients must be finite")
        object.__setattr__(self, "coeffs", tuple(float(c) for c in self.coeffs))

    @property
    def opencv_coeffs(self):
        """The coefficient vector cv2 takes (opencv: padded to 5 or 8)."""
        c = self.coeffs
        return np.array(c + (0.0,) if len(c) == 4 and self.model == "opencv" else c, np.float64)

    def to_json(self):
        return {"model": self.model, "coeffs": list(self.coeffs)}

    @classmethod
    def from_json(cls, data):
        return None if data is None else cls(str(data["model"]), tuple(data["coeffs"]))

    def distort(self, x, y, ops=NumpyOps):
        """Normalised undistorted (x, y) (= X/Z, Y/Z) -> distorted normalised coordinates."""
        if self.model == "fisheye":
            r = ops.sqrt(x * x + y * y)
            theta = ops.atan(r)
            k1, k2, k3, k4 = self.coeffs
            t2 = theta * theta
            theta_d = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
            scale = ops.select(r > 1e-12, theta_d / ops.select(r > 1e-12, r, 1.0), 1.0)
            return x * scale, y * scale
        k1, k2, p1, p2, k3, k4, k5, k6 = (self.coeffs + (0.0,) * 4)[:8]
        r2 = x * x + y * y
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xy = x * y
        return (x * radial + 2 * p1 * xy + p2 * (r2 + 2 * x * x),
                y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * xy)

    def undistort(self, xd, yd, ops=NumpyOps, steps=NEWTON_STEPS):
        """Distorted normalised coordinates -> undistorted (x, y): Newton's method on distort()
        (fisheye: on the 1-D radial equation)."""
        if self.model == "fisheye":
            k1, k2, k3, k4 = self.coeffs
            rd = ops.sqrt(xd * xd + yd * yd)
            theta = rd * 1.0
            for _ in range(steps):  # solve theta (1 + k1 t^2 + ...) = rd
                t2 = theta * theta
                f = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - rd
                df = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
                theta = theta - f / df
            scale = ops.select(rd > 1e-12, ops.tan(theta) / ops.select(rd > 1e-12, rd, 1.0), 1.0)
            return xd * scale, yd * scale
        x, y = xd * 1.0, yd * 1.0
        for _ in range(steps):
            fx, fy = self.distort(x, y, ops)
            (j11, j12), (j21, j22) = self._jacobian(x, y)
            ex, ey = fx - xd, fy - yd
            det = j11 * j22 - j12 * j21
            x = x - (j22 * ex - j12 * ey) / det
            y = y - (j11 * ey - j21 * ex) / det
        return x, y

    def unrepresentable_pixel(self, K, width, height):
        """None, or an image-border pixel (u, v) no ray reaches: the model folds back before
        it (a polynomial fitted to a narrower lens), so undistortion has no valid answer there."""
        u = np.concatenate([np.arange(width), np.arange(width), np.zeros(height), np.full(height, width - 1.0)])
        v = np.concatenate([np.zeros(width), np.full(width, height - 1.0), np.arange(height), np.arange(height)])
        yd = (v - K[1, 2]) / K[1, 1]
        xd = (u - K[0, 2] - K[0, 1] * yd) / K[0, 0]
        x, y = self.undistort(xd, yd, steps=30)
        fx, fy = self.distort(x, y)
        bad = ~(np.hypot(fx - xd, fy - yd) < 1e-9)
        if self.model == "opencv":
            (j11, j12), (j21, j22) = self._jacobian(x, y)
            bad |= ~(j11 * j22 - j12 * j21 > 0)  # beyond the fold: a root on the branch that maps backwards
        if bad.any():
            i = int(np.argmax(bad))
            return int(u[i]), int(v[i])
        return None

    def _jacobian(self, x, y):
        """d(xd, yd)/d(x, y) of the opencv model, analytic (float32 sensors cannot difference it)."""
        k1, k2, p1, p2, k3, k4, k5, k6 = (self.coeffs + (0.0,) * 4)[:8]
        r2 = x * x + y * y
        num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
        dnum = k1 + r2 * (2 * k2 + r2 * 3 * k3)
        dden = k4 + r2 * (2 * k5 + r2 * 3 * k6)
        radial = num / den
        dradial = (dnum * den - num * dden) / (den * den)  # d radial / d r2
        cross = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
        return ((radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x, cross),
                (cross, radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x))


@dataclass(frozen=True)
class ThinLens:
    """A thin lens: aperture radius (m) and the planar distance (m, camera z) it focuses at."""
    aperture_radius: float
    focus_distance: float

    def to_json(self):
        # strict JSON has no Infinity: a lens focused at infinity says so in a word (float() reads it)
        focus = self.focus_distance if np.isfinite(self.focus_distance) else "infinity"
        return {"aperture_radius_m": self.aperture_radius, "focus_distance_m": focus}

    @classmethod
    def from_json(cls, entry):
        if "aperture_radius_m" not in entry:
            return None
        return cls(float(entry["aperture_radius_m"]), float(entry["focus_distance_m"]))

    def blur_diameter_px(self, depth, focal_px):
        """The circle of confusion (pixels) of a point at planar depth `depth`."""
        return 2 * self.aperture_radius * focal_px * abs(1 / self.focus_distance - 1 / depth)


def parse_distortion(text, field="--distortion"):
    """'opencv:k1,k2,p1,p2[,k3...]' or 'fisheye:k1,k2,k3,k4' -> Distortion (InputError otherwise)."""
    model, _, values = str(text).partition(":")
    try:
        return Distortion(model.strip(), tuple(float(v) for v in values.split(",") if v.strip()))
    except ValueError as exc:
        raise InputError(f"{exc} in '{text}' (e.g. opencv:-0.2,0.05,0,0,0)", field=field) from None

"""A camera Mitsuba 3.9.1 lacks: OpenCV's K (any principal point, skew, fx != fy), OpenCV's lens
distortion (camera/lens.py) and a thin lens, in one sensor written in Python
(`mi.register_sensor`), which runs inside the vectorised kernels.

A film sample (Mitsuba's pixel i spans [i, i+1); OpenCV's pixel centres sit at integers) goes
through K^-1 and the same undistortion that gives the ground truth its pixel-centre rays, so a
sample at a pixel's centre through the lens centre is exactly the ground-truth ray (up to
float32). The thin lens focuses on the plane z = focus (camera axes): a lens point o and the
pinhole ray's point on that plane give the ray, so the in-focus plane stays sharp and the
principal point is wherever K puts it. Camera values are opaque Dr.Jit variables: a literal
would change the kernel's IR, and each change recompiles it.
"""
from camera.lens import drjit_ops

SENSOR_TYPE = "hsi_lens"
_registered = set()


def register(mi):
    """Register the sensor plugin with this Mitsuba variant (once)."""
    if mi.variant() in _registered:
        return
    import drjit as dr

    class LensSensor(mi.Sensor):
        def __init__(self, props):
            mi.Sensor.__init__(self, props)
            self.distortion = None
            self._values = {}
            self._placed = False  # the first set_camera fixes the distortion model

        def set_camera(self, K, camera_to_world, distortion, aperture_radius, focus_distance):
            """K (3, 3) OpenCV; camera_to_world (4, 4) OpenCV axes; aperture radius and focus
            distance in metres (radius 0: a pinhole)."""
            if self._placed and distortion != self.distortion:
                raise ValueError("a lens sensor keeps its distortion model (kernels are traced with it)")
            self.distortion, self._placed = distortion, True
            values = {"fx": K[0, 0], "s": K[0, 1], "cx": K[0, 2], "fy": K[1, 1], "cy": K[1, 2],
                      "aperture": aperture_radius, "inv_focus": 1.0 / focus_distance}  # 0: focused at infinity
            for r in range(3):
                for c in range(4):
                    values[f"m{r}{c}"] = camera_to_world[r, c]
            self._values = {k: dr.opaque(mi.Float, float(v)) for k, v in values.items()}

        def sample_ray(self, time, sample1, sample2, sample3, active=True):
            v = self._values
            size = self.film().size()
            u_px = sample2.x * size[0] - 0.5
            v_px = sample2.y * size[1] - 0.5
            yd = (v_px - v["cy"]) / v["fy"]
            xd = (u_px - v["cx"] - v["s"] * yd) / v["fx"]
            if self.distortion is not None:
                x, y = self.distortion.undistort(xd, yd, drjit_ops())
            else:
                x, y = xd, yd
            lens = mi.warp.square_to_uniform_disk_concentric(sample3) * v["aperture"]
            # towards the pinhole ray's point on the focus plane z = F, seen from the lens point,
            # divided by F (so F = infinity, every lens point's ray parallel to the pinhole's, is 0)
            d = mi.Vector3f(x - lens.x * v["inv_focus"], y - lens.y * v["inv_focus"], 1.0)
            d = dr.normalize(d)
            m = [[v[f"m{r}{c}"] for c in range(4)] for r in range(3)]
            origin = mi.Point3f(*(m[r][0] * lens.x + m[r][1] * lens.y + m[r][3] for r in range(3)))
            direction = mi.Vector3f(*(m[r][0] * d.x + m[r][1] * d.y + m[r][2] * d.z for r in range(3)))
            wavelengths, weight = self.sample_wavelengths(dr.zeros(mi.SurfaceInteraction3f), sample1, active)
            ray = mi.Ray3f(origin, direction, time, wavelengths)
            return ray, weight

        def sample_ray_differential(self, time, sample1, sample2, sample3, active=True):
            ray, weight = self.sample_ray(time, sample1, sample2, sample3, active)
            out = mi.RayDifferential3f(ray)
            out.has_differentials = False
            return out, weight

        def to_string(self):
            return f"LensSensor[distortion={self.distortion}]"

    mi.register_sensor(SENSOR_TYPE, lambda props: LensSensor(props))
    _registered.add(mi.variant())

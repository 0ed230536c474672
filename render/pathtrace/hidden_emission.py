"""A path tracer that leaves out only what a camera ray sees emitted, keeping everything else.

Mitsuba's `path` integrator with `hide_emitters` ends a camera path at a directly visible
emitter: the light's surface loses what it reflects (a light surface that reflects a lamp
beside it lost all of it; tests/test_denoise.py). The denoiser needs the directly visible
emission out of its input (emission.py adds it back) but the rest of the path in. This integrator runs Mitsuba's own `path` unchanged and
subtracts the depth-0 emission of each camera ray: the first hit's emitted radiance, or the
environment's for a miss. That is exactly the term `path` adds at depth 0 (MIS weight 1: no
emitter sample precedes a camera ray), and it draws no random numbers, so the path's samples are
the plain render's own."""

_REGISTERED = set()


def hidden_direct_emission_integrator(mi, max_depth):
    """An integrator (loaded once per Mitsuba variant and depth by the caller) rendering the path
    tracer's image minus what each camera ray sees emitted."""
    variant = mi.variant()
    if variant not in _REGISTERED:
        mi.register_integrator("hide_direct_emission", lambda props: _HideDirectEmission(mi, props))
        _REGISTERED.add(variant)
    return mi.load_dict({"type": "hide_direct_emission", "max_depth": int(max_depth)})


def _HideDirectEmission(mi, props):
    import drjit as dr

    class HideDirectEmission(mi.SamplingIntegrator):
        def __init__(self, props):
            super().__init__(props)
            self.path = mi.load_dict({"type": "path", "max_depth": props.get("max_depth", 8)})

        def sample(self, scene, sampler, ray, medium=None, active=True):
            result, valid, aovs = self.path.sample(scene, sampler, ray, medium, active)
            si = scene.ray_intersect(mi.Ray3f(ray), active)
            emitter = si.emitter(scene, active)  # the environment's on a miss
            direct = emitter.eval(si, active & (emitter != None))  # noqa: E711
            return dr.select(active, result - direct, result), valid, aovs

        def aov_names(self):
            return self.path.aov_names()

        def to_string(self):
            return "HideDirectEmission[path]"

    return HideDirectEmission(props)

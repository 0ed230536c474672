"""Path tracing: the Mitsuba scene of a sequence (scene.py, materials.py, lights.py), RGB and
its seeds (rgb.py), denoising (denoise.py) with directly visible emitters rendered apart
(emission.py, hidden_emission.py), and the per-sequence spp pilot (spp_pilot.py)."""

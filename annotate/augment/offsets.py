"""IK-target offsets of B.5: linear decay in a window (A3) and the norm-weighted blend of
overlapping offsets (A5/A6), with the smoothness bounds they satisfy (A4, A13)."""
import numpy as np

WINDOW = 30  # frames (W of A3)


def decay_weights(frames, contact_frames, window=WINDOW):
    """(T,) weight of an offset: 1 on its contact frames, falling linearly to 0 at `window`
    frames from the nearest of them — A3's (1 − |t − T|/W) with T the nearest contact frame."""
    t = np.arange(frames)
    contact_frames = np.asarray(sorted(contact_frames))
    if len(contact_frames) == 0:
        return np.zeros(frames)
    pos = np.searchsorted(contact_frames, t)
    left = contact_frames[np.clip(pos - 1, 0, len(contact_frames) - 1)]
    right = contact_frames[np.clip(pos, 0, len(contact_frames) - 1)]
    gap = np.minimum(np.abs(t - left), np.abs(t - right))
    return np.clip(1.0 - gap / window, 0.0, 1.0)


def decayed_offset(offset, frames, contact_frame, window=WINDOW):
    """A3: v_t = (1 − |t − T|/W)·v for |t − T| < W, else 0. offset (3,) -> (T, 3)."""
    return decay_weights(frames, [contact_frame], window)[:, None] * np.asarray(offset, float)[None]


def blend(offsets):
    """A5: Σ_i |v_it| v_it / Σ_i |v_it| for per-frame offsets [(T, 3), ...] -> (T, 3)."""
    stack = np.stack(offsets)                       # (N, T, 3)
    norms = np.linalg.norm(stack, axis=2)           # (N, T)
    total = norms.sum(axis=0)
    weighted = (norms[:, :, None] * stack).sum(axis=0)
    return np.where(total[:, None] > 0, weighted / np.maximum(total, 1e-300)[:, None], 0.0)


def a4_bound(trajectory, offset_norm, window=WINDOW):
    """|l_{t+1} − l_t| + |v|/W per step (T−1,)."""
    return np.linalg.norm(np.diff(trajectory, axis=0), axis=1) + offset_norm / window


def a13_bound(trajectory, norm_1, norm_2, window=WINDOW):
    """|l_{t+1} − l_t| + 4(|v1| + |v2|)/W per step (T−1,)."""
    return np.linalg.norm(np.diff(trajectory, axis=0), axis=1) + 4.0 * (norm_1 + norm_2) / window

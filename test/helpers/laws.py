"""Inputs that drive a control law through every term (shared by the compiled and the lean-step tests)."""
import numpy as np


def trajectory(reference, n, steps, seed, variable_dt):
    """States off the reference (|e| on both sides of the boundary layers, ė of both signs), times with a
    constant or a jittered period (±30 %): a list of (t, q, q̇, reference sample)."""
    rng = np.random.default_rng(seed)
    dts = 1e-3 * (1.0 + (0.3 * rng.uniform(-1, 1, steps) if variable_dt else np.zeros(steps)))
    t = np.concatenate([[0.0], np.cumsum(dts[:-1])])
    out = []
    for k in range(steps):
        ref = reference(t[k])
        q = ref.q_d + 0.02 * np.sin(7.0 * t[k] + np.arange(n)) + 1e-3 * rng.standard_normal(n)
        dq = ref.dq_d + 0.3 * np.cos(5.0 * t[k] + 2.0 * np.arange(n)) + 1e-2 * rng.standard_normal(n)
        out.append((float(t[k]), q, dq, ref))
    return out

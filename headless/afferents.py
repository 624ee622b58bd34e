"""Proprioceptive afferent firing estimated from a run's muscle states (docs/muscles.md).

Group Ia (muscle spindle primary), Prochazka & Gorassini (1998), J Physiol 507:277-291,
their model 6 fitted to cat hamstring spindles in normal stepping:
    Ia = 4.3 sign(v) |v|^0.6 + 2 d + 100 a + 80
Group II (spindle secondary) and Ib (Golgi tendon organ), Prochazka (1999), Prog Brain
Res 123:133-142:
    II = 13.5 d + 20 a + 80
    Ib = 333 F / F0
with v the fibre's stretch velocity (mm/s), d its stretch from its length at the run's
start (mm), a the activation standing in for the EMG term (fusimotor drive linked to
muscle activation, 0..1), F the tendon force and F0 the maximum isometric force;
rates in impulses/s, none below zero."""

from __future__ import annotations

import json

import numpy as np

IA_VELOCITY, IA_EXPONENT, IA_LENGTH, IA_EMG, IA_MEAN = 4.3, 0.6, 2.0, 100.0, 80.0
II_LENGTH, II_EMG, II_MEAN = 13.5, 20.0, 80.0
IB_FORCE = 333.0


def ia_rate(velocity_mm_s, stretch_mm, activation):
    v = np.asarray(velocity_mm_s, dtype=float)
    rate = IA_VELOCITY * np.sign(v) * np.abs(v) ** IA_EXPONENT + IA_LENGTH * np.asarray(stretch_mm) \
        + IA_EMG * np.asarray(activation) + IA_MEAN
    return np.maximum(rate, 0.0)


def ii_rate(stretch_mm, activation):
    return np.maximum(II_LENGTH * np.asarray(stretch_mm) + II_EMG * np.asarray(activation) + II_MEAN, 0.0)


def ib_rate(force, max_isometric_force):
    return np.maximum(IB_FORCE * np.asarray(force) / np.asarray(max_isometric_force), 0.0)


def has_muscles(log) -> bool:
    return "muscles/fiber_length" in log.data


def _spec(log) -> dict:
    spec = log.attrs.get("controller")
    return json.loads(spec) if isinstance(spec, str) else (spec or {})


def muscle_names(log) -> list[str]:
    n = log.data["muscles/fiber_length"].shape[1]
    return list(_spec(log).get("muscles", [f"muscle{k}" for k in range(n)]))


def afferent_rates(log) -> dict[str, dict[str, np.ndarray]]:
    """Muscle -> {"Ia", "II", "Ib"} rates (impulses/s) per logged step (Ib needs the
    maximum isometric forces the muscles controller records in the log)."""
    names = muscle_names(log)
    max_isometric_forces = dict(zip(names, _spec(log).get("max_isometric_force", [])))
    fiber = log.data["muscles/fiber_length"]
    velocity = log.data["muscles/fiber_velocity"]
    activation = log.data["muscles/activation"]
    force = log.data["muscles/tendon_force"]
    out = {}
    for k, name in enumerate(names):
        stretch = (fiber[:, k] - fiber[0, k]) * 1e3
        rates = {"Ia": ia_rate(velocity[:, k] * 1e3, stretch, activation[:, k]),
                 "II": ii_rate(stretch, activation[:, k])}
        if max_isometric_forces and name in max_isometric_forces:
            rates["Ib"] = ib_rate(force[:, k], max_isometric_forces[name])
        out[name] = rates
    return out

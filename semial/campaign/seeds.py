"""Every random draw of a campaign comes from one of these streams, each seeded by the run's
seed and the stream's own numbers, so a mission's draws do not depend on what ran before it
(a resumed run draws what an uninterrupted one does) and a new stream changes no old one.

==================================  ==========================================
stream                              seed
==================================  ==========================================
mission m (flight, labels, pseudo)  ``[seed, m]``
mission m's clicks                  ``[seed, m, CLICK_STREAM]``
mission m's held-out images         ``[seed, m, HOLDOUT_STREAM]``
``self``'s held-out warm-up images  ``[seed, WARMUP_STREAM, HOLDOUT_STREAM]``
``self``'s warm-up images           ``[seed, WARMUP_STREAM]``
validation views                    ``[seed, VALIDATION_STREAM]``
a sequence's memory, deployment i   ``[seed, MEMORY_STREAM, i]``
MC dropout and re-training (torch)  :func:`mission_seed` (one integer)
evaluation re-training j (torch)    :func:`evaluation_seed` (one integer)
==================================  ==========================================
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "CLICK_STREAM",
    "EVALUATION_STREAM",
    "HOLDOUT_STREAM",
    "MEMORY_STREAM",
    "VALIDATION_STREAM",
    "WARMUP_STREAM",
    "evaluation_seed",
    "mission_seed",
    "seed_stream",
]

WARMUP_STREAM = 10_000
VALIDATION_STREAM = 20_000
CLICK_STREAM = 30_000
"""The clicks draw from their own generator, so the other draws of a mission are those of
``semi``."""
MEMORY_STREAM = 40_000
HOLDOUT_STREAM = 50_000
EVALUATION_STREAM = 60_000
"""Evaluation re-trainings draw their training seeds from their own stream."""
"""Held-out validation images (``validation = "held_out"``) draw from their own generator,
so a campaign with dense validation draws what it drew before the setting existed."""


def seed_stream(seed: int, *stream: int) -> np.random.Generator:
    """The generator of stream ``stream`` of the run of seed ``seed``."""
    return np.random.default_rng([seed, *stream])


def mission_seed(seed: int, mission: int) -> int:
    """The torch seed of mission ``mission``'s MC dropout and re-training (batch order,
    dropout), distinct per mission and run seed."""
    return seed * 1000 + mission


def evaluation_seed(seed: int, mission: int, index: int) -> int:
    """The torch seed of mission ``mission``'s evaluation re-training ``index`` (0-based):
    from its own stream, so it is none of the campaign's :func:`mission_seed` values in
    practice and adding re-trainings changes no other draw."""
    state = np.random.SeedSequence([seed, mission, EVALUATION_STREAM, index]).generate_state(1)
    return int(state[0])

"""Every random stream of a run, named, each a child of the scenario seed.

A stream is ``SeedSequence(seed, spawn_key=(stream, *key))``: streams are independent of each other
and reproducible for a seed, whatever else draws from the other streams.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class Stream(IntEnum):
    """The named random streams of a run, each seeded from the scenario's seed."""

    PLACEMENT = 0  # initial positions of a uniform_box placement
    PLANT = 1  # measurement noise and model uncertainty
    LINK = 2  # one per directed link j -> i: loss, jitter, duplication, reordering
    VOTES = 3  # one per directed link j -> i: the same draws for the accommodation's vote messages
    RECOVERY = 4  # one per link j -> i and leg (0 request, 1 reply): the retransmissions' own draws


def generator(seed: int, stream: Stream, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(stream), *key)))

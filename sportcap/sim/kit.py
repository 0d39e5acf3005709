"""What the players' bodies reflect at the LiDARs' 865 nm: kit by team, skin by player.

A sensor's intensity (reflectivity) of a return depends on the surface's material, so players in
different kits return differently bright points, and that tells opponents in contact apart. The
simulator assumes a light kit for team 0, a dark one for team 1 and black for the referees
(diffuse reflectivity in the near infrared: white polyester about 0.7-0.8, dark dyes 0.1-0.3),
skin of 0.35-0.6 per player (the range of skin tones at 865 nm), dark boots. The kit covers what a
shirt and shorts cover (and a footballer's socks), by each hit point's SMPL part.
"""

from __future__ import annotations

import numpy as np

KIT = {0: 0.75, 1: 0.3, 2: 0.12}  # team -> kit reflectivity (2: referees)
SKIN = (0.35, 0.6)
BOOTS = 0.2
SHIRT_AND_SHORTS = (0, 1, 2, 3, 6, 9, 13, 14, 16, 17)  # SMPL parts: pelvis, hips, spine, collars, upper arms
SHINS = (4, 5)  # below the knees: socks in football, skin in basketball
FEET = (7, 8, 10, 11)


def body_reflectivity(team: np.ndarray, sport: str, seed: int) -> np.ndarray:
    """(P, 24) diffuse reflectivity of each player's SMPL parts, from (P,) teams (0, 1, 2 =
    referee); the skin tones are drawn from `seed`."""
    skin = np.random.default_rng(seed).uniform(*SKIN, len(team))
    out = np.repeat(skin[:, None], 24, axis=1)
    kit = np.array([KIT.get(int(t), KIT[2]) for t in team])
    out[:, list(SHIRT_AND_SHORTS) + (list(SHINS) if sport == "football" else [])] = kit[:, None]
    out[:, list(FEET)] = BOOTS
    return out

"""The movement sets of the simulated studies (offline and teleoperation) and the
nominal place of each movement's pressure pattern on the bracelet (docs/data.md)."""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["MOVEMENTS", "NOMINAL_CENTRES", "TELEOP_MOVEMENTS", "check_movements"]

#: Degrees of freedom (one expert each), in the order of the stimulus columns.
MOVEMENTS = (
    "wrist_flexion",
    "wrist_extension",
    "wrist_supination",
    "thumb_flexion",
    "index_flexion",
    "little_finger_flexion",
)
#: Movements of the teleoperation study (docs/sources.md#teleoperation), in the
#: order of the stimulus columns and of the model outputs: wrist flexion / extension
#: drive the arm forward / backward, power grasp / fingers extension close / open
#: the hand.
TELEOP_MOVEMENTS = (
    "wrist_flexion",
    "wrist_extension",
    "power_grasp",
    "fingers_extension",
)

#: Nominal pattern centre (row along, column around) of every known movement.
#: Illustrative placement only: the offline six are spread around the circumference
#: and along the forearm so that they overlap partly, as muscle groups do; no anatomy
#: is claimed. The two hand movements of the teleoperation set sit 2 rows distal of
#: the wrist movement on the same side of the forearm and 5 columns towards the other
#: side: the finger flexors share the flexor (volar) side with the wrist flexors, the
#: finger extensors the extensor (dorsal) side with the wrist extensors (assumed;
#: symmetric, so neither direction of the arm is favoured by construction).
NOMINAL_CENTRES: dict[str, tuple[float, float]] = {
    "wrist_flexion": (2.5, 6.0),
    "wrist_extension": (2.5, 26.0),
    "wrist_supination": (1.5, 16.0),
    "thumb_flexion": (5.0, 10.0),
    "index_flexion": (4.5, 2.0),
    "little_finger_flexion": (4.0, 34.0),
    "power_grasp": (4.5, 11.0),
    "fingers_extension": (4.5, 21.0),
}


def check_movements(movements: Sequence[str]) -> tuple[str, ...]:
    """``movements`` as a tuple of distinct names of :data:`NOMINAL_CENTRES`."""
    movements = tuple(movements)
    unknown = [m for m in movements if m not in NOMINAL_CENTRES]
    if not movements or unknown or len(set(movements)) != len(movements):
        raise ValueError(
            f"movements must be distinct names from {tuple(NOMINAL_CENTRES)}; "
            f"found {movements!r}"
        )
    return movements

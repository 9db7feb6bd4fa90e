"""Track management and the one tracker step (``docs/tracks.md``).

``TrackTable`` (defined in :mod:`jaxmtt.types`) is re-exported here, where a tracking user looks
for it.
"""

from jaxmtt.tracks.management import birth, clear_slots, confirm_and_delete, empty_table
from jaxmtt.tracks.tracker import ScanDiagnostics, tracker_step
from jaxmtt.types import CONFIRMED, EMPTY, TENTATIVE, TrackTable

__all__ = [
    "CONFIRMED",
    "EMPTY",
    "TENTATIVE",
    "ScanDiagnostics",
    "TrackTable",
    "birth",
    "clear_slots",
    "confirm_and_delete",
    "empty_table",
    "tracker_step",
]

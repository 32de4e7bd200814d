"""Observers of a run: recorders (MCAP, rerun), the live frame codec, readers.

The recorders import their I/O libraries; the engine imports none of this package.
"""

from sph_service.observers.frame_codec import decode_frame, decode_header, encode_frame, run_id_hash
from sph_service.observers.multi import Fanout, ObserverError

__all__ = [
    "Fanout",
    "ObserverError",
    "decode_frame",
    "decode_header",
    "encode_frame",
    "run_id_hash",
]

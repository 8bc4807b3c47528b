"""The bus: Zenoh session, key expressions, validating codecs, liveliness."""

from cormorant.bus.codec import CodecError, Rejections, decode, encode
from cormorant.bus.keys import Keys
from cormorant.bus.session import Bus, BusError, open_session, zenoh_config

__all__ = [
    "Bus",
    "BusError",
    "CodecError",
    "Keys",
    "Rejections",
    "decode",
    "encode",
    "open_session",
    "zenoh_config",
]

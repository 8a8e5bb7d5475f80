"""The link to the strut board: the framed, CRC-checked protocol of protocol/SPEC.md."""

from __future__ import annotations

from .codec import (
    CodecError,
    DecodeError,
    EncodeError,
    Message,
    StreamDecoder,
    decode_frame,
    encode,
)

__all__ = [
    "CodecError",
    "DecodeError",
    "EncodeError",
    "Message",
    "StreamDecoder",
    "decode_frame",
    "encode",
]

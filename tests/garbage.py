"""Garbage for every key the station subscribes to: malformed, oversized and wrong-schema payloads
(hypothesis strategies), each one checked to be something the key's codec rejects.

Used by ``tests/integration/test_bus_garbage.py`` (a bounded count against a running station) and
``bench/bus_garbage.py`` (the streams' rates while it comes)."""

from __future__ import annotations

import json
import struct
from typing import Any

from cormorant.bus.codec import CodecError, decode
from cormorant.bus.keys import STEREO, WORLD_SCENE
from cormorant.config import BusConfig
from cormorant.msgs.stereo import StereoDecodeError, decode_stereo
from cormorant.msgs.types import MESSAGE_TYPES, Message, OperatorCommand
from cormorant.sim.scene_codec import SceneDecodeError, check_frame
from hypothesis import strategies as st

MAX_JSON = BusConfig().max_message_bytes
#: what a query on these keys carries (their queryables validate it)
QUERY_TYPES: dict[str, type[Message]] = {"service/command": OperatorCommand}
#: queries that carry nothing: any payload on them is a rejection
EMPTY_QUERIES = {"service/status"}
QUERY_KEYS = {*QUERY_TYPES, *EMPTY_QUERIES}

_json_scalar = (
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=20)
)
_json = st.recursive(
    _json_scalar,
    lambda kids: (
        st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=10), kids, max_size=4)
    ),
    max_leaves=12,
)


def _example(t: type[Message]) -> dict[str, Any]:
    """A plausible object of ``t``'s shape: every required field, with a value of a wrong type."""
    return {name: "?" for name, f in t.model_fields.items() if f.is_required()}


def _other_types() -> st.SearchStrategy[dict[str, Any]]:
    return st.sampled_from(sorted(MESSAGE_TYPES)).map(lambda k: _example(MESSAGE_TYPES[k]))


#: JSON that is no message of the key's type: random values, wrong types, not finite numbers
_wrong_schema = st.one_of(
    st.dictionaries(st.text(max_size=12), _json, max_size=6).map(json.dumps),
    _other_types().map(json.dumps),
    _json.map(json.dumps),
    st.sampled_from(
        [
            '{"stamp": NaN}',
            '{"stamp": Infinity, "forces_n": [1, 2, 3, 4]}',
            '{"stamp": 1.0, "forces_n": [NaN, 0, 0, 0]}',
            '{"stamp": "soon"}',
            '{"stamp": 1e999, "detected": true}',
        ]
    ),
).map(str.encode)

#: bytes that are no JSON at all, or JSON cut short
_malformed = st.one_of(
    st.binary(max_size=600),
    st.text(max_size=200).map(lambda s: ("{" + s).encode("utf-8", "surrogatepass")),
    st.integers(1, 40).map(lambda n: b"[" * n * 1000),  # nested deeper than any parser goes
    st.binary(min_size=1, max_size=40).map(lambda b: b'{"stamp": 1.0, "x": "' + b),
)

#: over bus.max_message_bytes: rejected before parsing
_oversized = st.sampled_from([b"{" + b" " * MAX_JSON + b"}", b"\x00" * (MAX_JSON + 1)])


def _stereo_header(h: dict[str, Any]) -> bytes:
    body = json.dumps(h).encode()
    return b"CST1" + struct.pack("<I", len(body)) + body


_stereo_garbage = st.one_of(
    st.binary(max_size=600),
    st.binary(max_size=200).map(lambda b: b"CST1" + b),
    st.fixed_dictionaries(
        {
            "stamp": st.floats(allow_nan=False) | st.text(max_size=3),
            "width": st.integers(-5, 100_000),
            "height": st.integers(-5, 100_000),
            "encoding": st.sampled_from(["bgr8", "mono8", "jpeg", "png", "rgb16"]),
            "left_len": st.integers(-10, 64),
            "right_len": st.integers(-10, 64),
        }
    ).flatmap(lambda h: st.binary(max_size=128).map(lambda tail: _stereo_header(h) + tail)),
    st.just(_stereo_header({"stamp": 0, "width": 8000, "height": 8000}) + b"\x00" * 6_000_000),
)

_scene_garbage = st.one_of(
    st.binary(max_size=600),
    st.binary(max_size=200).map(lambda b: b"CSC1" + b),
    _json.map(lambda j: json.dumps({"arrays": [["<f8", [10**9], 0]], "x": j}).encode()).map(
        lambda body: b"CSC1" + struct.pack("<I", len(body)) + body
    ),
)


def rejected(suffix: str, payload: bytes) -> bool:
    """True when the codec of the key ``suffix`` rejects ``payload`` (what the station must do)."""
    if suffix in EMPTY_QUERIES:
        return bool(payload)
    if suffix == STEREO:
        try:
            decode_stereo(payload)
        except StereoDecodeError:
            return True
        return False
    if suffix == WORLD_SCENE:
        try:
            check_frame(payload)  # what the camera twin checks as each frame arrives
        except SceneDecodeError:
            return True
        return False
    t = QUERY_TYPES.get(suffix) or MESSAGE_TYPES.get(suffix)
    if t is None:
        return True
    if len(payload) > MAX_JSON:
        return True
    try:
        decode(payload, t)
    except CodecError:
        return True
    return False


def payloads(suffix: str) -> st.SearchStrategy[bytes]:
    """Garbage for the key ``suffix``, each payload one the key's codec rejects."""
    if suffix == STEREO:
        base = _stereo_garbage
    elif suffix == WORLD_SCENE:
        base = _scene_garbage
    else:
        base = st.one_of(_wrong_schema, _wrong_schema, _malformed, _oversized)
    return base.filter(lambda p: rejected(suffix, p))


def draw(keys: list[str], n: int, prefix: str) -> list[tuple[str, bytes]]:
    """``n`` (key, garbage) pairs over full ``keys`` under the dock's ``prefix``, reproducible
    (hypothesis, derandomized): what the garbage test and bench/bus_garbage.py send."""
    from hypothesis import HealthCheck, given, settings

    out: list[tuple[str, bytes]] = []

    @settings(
        max_examples=n,
        deadline=None,
        database=None,
        derandomize=True,
        suppress_health_check=list(HealthCheck),
    )
    @given(
        st.sampled_from(keys).flatmap(lambda k: st.tuples(st.just(k), payloads(k[len(prefix) :])))
    )
    def collect(kp: tuple[str, bytes]) -> None:
        out.append(kp)

    collect()
    return out

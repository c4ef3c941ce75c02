"""Write the golden test vectors, vectors/*.json, from the codec.

Run ``python -m firmware_protocol.make_vectors`` after a change to the protocol.

Each file is a list of ``{"message", "signals", "id", "data", "serial"}``: the protocol name, the
DBC signal values (raw for integers and enumerations, physical for scaled signals, as cantools
decodes them), the arbitration id, the CAN data and the serial-link bytes (delimiter included),
both in hex. The values sit on the edges of every signal's range and walk every E2E counter.
TRUE_POSE is also built from inputs that wrap (8-bit SYNC counters, positions beyond the int22
range); its vectors hold what the frame carries, so they pin the wrapping bit for bit.
The tests check that the files are what this script writes, and that cantools and the C code
agree with every entry. Building the vectors is pure computation; only ``main`` writes files.
"""

from __future__ import annotations

import itertools
import json
import math

from .enums import (
    CommandCode,
    DriverState,
    EncoderStatus,
    FaultCode,
    ParamId,
    ParamOperation,
    ParamStatus,
    ValueType,
    WheelSide,
)
from .files import VECTORS_DIR
from .messages import (
    HEADING_SCALE_RAD,
    POSE_SCALE_M,
    Command,
    Encoder,
    Fault,
    Heartbeat,
    Message,
    ParamRequest,
    ParamResponse,
    Sync,
    Torque,
    TruePose,
    decode,
    message_name,
)
from .params import PARAMETERS, float32, read_request
from .serial_framing import encode_serial

Vector = dict[str, object]

_NODES = (1, 2, 31)
_INT16_EDGES = (0, 1, -1, 32767, -32768, 1234, -5678)
_INT32_EDGES = (0, 1, -1, 65535, 65536, -65536, 2**31 - 1, -(2**31), 123456789)
_FLOAT32_EDGES = (
    0.0,
    -0.0,
    1.5,
    -2.25,
    float32(0.1),
    float32(3.4028234663852886e38),
    float32(-3.4028234663852886e38),
    float32(1.401298464324817e-45),
    float32(1.1754943508222875e-38),
)


def _vector(message: Message) -> Vector:
    frame = message.encode()
    decoded = decode(frame)
    signals = decoded.signals()
    if isinstance(decoded, Encoder | Torque):
        signals = {"crc": frame.data[0], **signals}
    return {
        "message": message_name(decoded),
        "signals": signals,
        "id": frame.arbitration_id,
        "data": frame.data.hex(),
        "serial": encode_serial(frame).hex(),
    }


def _sync() -> list[Message]:
    return [Sync(counter) for counter in (0, 1, 15, 16, 127, 128, 254, 255)]


def _command() -> list[Message]:
    return [Command(node, command) for node in (0, *_NODES) for command in CommandCode]


def _torque() -> list[Message]:
    pairs = list(itertools.product(_INT16_EDGES, repeat=2))
    return [
        Torque(index % 16, left * 0.001, right * 0.001) for index, (left, right) in enumerate(pairs)
    ]


def _encoder() -> list[Message]:
    vectors: list[Message] = []
    index = 0
    for node in _NODES:
        for position, speed in itertools.product(_INT32_EDGES, _INT16_EDGES):
            status = EncoderStatus(index % 16)
            vectors.append(Encoder(node, index % 16, position, speed * 0.001, status))
            index += 1
    return vectors


def _heartbeat() -> list[Message]:
    vectors: list[Message] = []
    for index, (state, fault) in enumerate(itertools.product(DriverState, FaultCode)):
        vectors.append(
            Heartbeat(
                _NODES[index % 3],
                state,
                fault,
                protocol_major=(1, 0, 255)[index % 3],
                protocol_minor=(0, 255, 7)[index % 3],
                params_unsaved=bool(index & 1),
                wheel_side=WheelSide(index >> 1 & 1),
                torque_rejects=(0, 1, 255)[index % 3],
                temperature_c=(-128, 25, 127, 0)[index % 4],
                supply_voltage_v=(0, 96, 255, 1)[index % 4] * 0.25,
            )
        )
    return vectors


def _fault() -> list[Message]:
    return [
        Fault(
            _NODES[index % 3],
            code,
            DriverState(index % 4),
            detail=(0, 1, 65535)[index % 3],
            uptime_ms=(0, 25, 2**32 - 1, 86_400_000)[index % 4],
        )
        for index, code in enumerate(FaultCode)
    ]


def _typed_values() -> list[tuple[ValueType, int | float]]:
    return [
        *((ValueType.UINT32, value) for value in (0, 1, 25, 2**31, 2**32 - 1)),
        *((ValueType.INT32, value) for value in (0, 1, -1, 2**31 - 1, -(2**31))),
        *((ValueType.FLOAT32, value) for value in _FLOAT32_EDGES),
    ]


def _param_request() -> list[Message]:
    vectors: list[Message] = []
    for index, spec in enumerate(PARAMETERS.values()):
        vectors.append(read_request(_NODES[index % 3], spec.param_id, tag=index))
        if spec.default is not None:
            for value in (spec.default, spec.minimum, spec.maximum):
                held = float32(value) if spec.value_type is ValueType.FLOAT32 else value
                vectors.append(
                    ParamRequest(
                        _NODES[index % 3],
                        ParamOperation.WRITE,
                        spec.param_id,
                        spec.value_type,
                        held,
                        tag=255 - index,
                    )
                )
    for param_id in (0, 200, 255):
        vectors.append(ParamRequest(2, ParamOperation.READ, param_id, ValueType.NONE, 0, tag=0))
    for index, (value_type, value) in enumerate(_typed_values()):
        vectors.append(
            ParamRequest(
                31, ParamOperation.WRITE, ParamId.TORQUE_LIMIT_NM, value_type, value, index
            )
        )
    return vectors


def _param_response() -> list[Message]:
    vectors: list[Message] = []
    for index, status in enumerate(ParamStatus):
        param_id = (0, 250, 255)[index % 3]
        vectors.append(
            ParamResponse(_NODES[index % 3], status, param_id, ValueType.NONE, 0, tag=index)
        )
    for index, (value_type, value) in enumerate(_typed_values()):
        param_id = (ParamId.FIRMWARE_VERSION, ParamId.MOTOR_DIRECTION, ParamId.TORQUE_LIMIT_NM)[
            int(value_type) - 1
        ]
        vectors.append(
            ParamResponse(_NODES[index % 3], ParamStatus.OK, param_id, value_type, value, index)
        )
    vectors.append(ParamResponse(1, ParamStatus.OK, ParamId.NODE_ID, ValueType.UINT32, 1, 255))
    return vectors


_POSE_RAWS = (
    *(0, 1, -1, 2**21 - 1, -(2**21), 123456, -654321),
    # Beyond the int22 range: each is sent as the raw congruent to it modulo 2^22.
    *(2**21, -(2**21) - 1, 2**22, 2**22 + 1, -(2**22) - 1, 3 * 2**22 - 7, -(100 * 2**22) + 4321),
)
"""Raw x and y (10 um steps)."""
_POSE_COUNTERS = (0, 15, 16, 255, 37, 128, 1, 254, 7, 8, 14, 200, 31, 240)
"""SYNC counters: the frame carries their low 4 bits."""
_HEADING_RAWS = (0, 31416, -31416, 32767, -32768, 1, -1)


def _true_pose() -> list[Message]:
    return [
        TruePose(
            counter,
            x * POSE_SCALE_M,
            y * POSE_SCALE_M,
            _HEADING_RAWS[index % len(_HEADING_RAWS)] * HEADING_SCALE_RAD,
        )
        for index, (counter, x, y) in enumerate(
            zip(_POSE_COUNTERS, _POSE_RAWS, reversed(_POSE_RAWS), strict=True)
        )
    ]


BUILDERS = {
    "sync": _sync,
    "command": _command,
    "torque": _torque,
    "encoder": _encoder,
    "heartbeat": _heartbeat,
    "fault": _fault,
    "param_request": _param_request,
    "param_response": _param_response,
    "true_pose": _true_pose,
}
"""File stem -> the messages of that file."""


def build_vectors() -> dict[str, list[Vector]]:
    """File stem -> its vectors."""
    return {name: [_vector(message) for message in build()] for name, build in BUILDERS.items()}


def render(vectors: list[Vector]) -> str:
    """The JSON text of one file: one vector per line."""
    for vector in vectors:
        for value in vector["signals"].values():  # type: ignore[attr-defined]
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"vector {vector} holds a non-finite value")
    return "[\n" + ",\n".join(json.dumps(vector) for vector in vectors) + "\n]\n"


def main() -> None:
    """Write every vectors/*.json file."""
    VECTORS_DIR.mkdir(exist_ok=True)
    for name, vectors in build_vectors().items():
        (VECTORS_DIR / f"{name}.json").write_text(render(vectors), encoding="utf-8")
        print(f"{name}.json: {len(vectors)} vectors")


if __name__ == "__main__":
    main()

"""RTDE package formats (UR's RTDE guide, protocol version 2): header uint16 size + uint8 type, big-endian;
the output variables the stand-in serves and their types; recipes packed with struct. Pure functions."""

from __future__ import annotations

import struct
from dataclasses import dataclass

HEADER = struct.Struct(">HB")
REQUEST_PROTOCOL_VERSION, GET_URCONTROL_VERSION, TEXT_MESSAGE = ord("V"), ord("v"), ord("M")
DATA_PACKAGE, SETUP_OUTPUTS, SETUP_INPUTS, START, PAUSE = ord("U"), ord("O"), ord("I"), ord("S"), ord("P")

FORMATS = {"BOOL": "?", "UINT8": "B", "UINT32": "I", "UINT64": "Q", "INT32": "i", "DOUBLE": "d",
           "VECTOR3D": "3d", "VECTOR6D": "6d", "VECTOR6INT32": "6i", "VECTOR6UINT32": "6I"}
WIDTHS = {"VECTOR3D": 3, "VECTOR6D": 6, "VECTOR6INT32": 6, "VECTOR6UINT32": 6}

_V6 = ("target_q target_qd target_qdd target_current target_moment actual_q actual_qd actual_qdd actual_current "
       "actual_current_as_torque actual_moment joint_control_output actual_TCP_pose actual_TCP_speed "
       "actual_TCP_force target_TCP_pose target_TCP_speed joint_temperatures actual_joint_voltage ft_raw_wrench "
       "payload_inertia").split()
_DOUBLE = ("timestamp actual_execution_time speed_scaling target_speed_fraction actual_momentum "
           "actual_main_voltage actual_robot_voltage actual_robot_current standard_analog_input0 "
           "standard_analog_input1 standard_analog_output0 standard_analog_output1 payload tool_analog_input0 "
           "tool_analog_input1 tool_output_voltage tool_output_current tool_temperature").split()
OUTPUT_TYPES: dict[str, str] = {
    **{n: "VECTOR6D" for n in _V6}, **{n: "DOUBLE" for n in _DOUBLE},
    "actual_digital_input_bits": "UINT64", "actual_digital_output_bits": "UINT64", "robot_mode": "INT32",
    "joint_mode": "VECTOR6INT32", "safety_mode": "INT32", "safety_status": "INT32", "runtime_state": "UINT32",
    "robot_status_bits": "UINT32", "safety_status_bits": "UINT32", "actual_tool_accelerometer": "VECTOR3D",
    "payload_cog": "VECTOR3D", "elbow_position": "VECTOR3D", "elbow_velocity": "VECTOR3D",
    "output_bit_registers0_to_31": "UINT32", "output_bit_registers32_to_63": "UINT32", "tool_mode": "UINT32",
    **{f"output_int_register_{i}": "INT32" for i in range(48)},
    **{f"output_double_register_{i}": "DOUBLE" for i in range(48)},
}
INPUT_TYPES: dict[str, str] = {
    **{f"input_int_register_{i}": "INT32" for i in range(48)},
    **{f"input_double_register_{i}": "DOUBLE" for i in range(48)},
    "external_force_torque": "VECTOR6D", "speed_slider_mask": "UINT32", "speed_slider_fraction": "DOUBLE",
    "standard_digital_output_mask": "UINT8", "standard_digital_output": "UINT8",
    "configurable_digital_output_mask": "UINT8", "configurable_digital_output": "UINT8",
    "tool_digital_output_mask": "UINT8", "tool_digital_output": "UINT8",
    "standard_analog_output_mask": "UINT8", "standard_analog_output_type": "UINT8",
    "standard_analog_output_0": "DOUBLE", "standard_analog_output_1": "DOUBLE",
    "input_bit_registers0_to_31": "UINT32", "input_bit_registers32_to_63": "UINT32",
}


def package(kind: int, payload: bytes = b"") -> bytes:
    return HEADER.pack(HEADER.size + len(payload), kind) + payload


def split_packages(buffer: bytearray) -> list[tuple[int, bytes]]:
    """Take every complete package off the front of `buffer` (in place): [(type, payload)]."""
    out = []
    while len(buffer) >= HEADER.size:
        size, kind = HEADER.unpack_from(buffer)
        if size < HEADER.size:
            raise ValueError(f"RTDE package with size {size} < header")
        if len(buffer) < size:
            break
        out.append((kind, bytes(buffer[HEADER.size:size])))
        del buffer[:size]
    return out


def text_message(text: str, source: str = "ur-sim", level: int = 1) -> bytes:
    """An RTDE text message (protocol v2: length-prefixed message and source, then the warning level)."""
    msg, src = text.encode()[:255], source.encode()[:255]
    return package(TEXT_MESSAGE, bytes([len(msg)]) + msg + bytes([len(src)]) + src + bytes([level]))


@dataclass(frozen=True)
class Recipe:
    """A negotiated recipe: its id, the variables in order and their struct layout ('' when some are unknown)."""

    recipe_id: int
    names: tuple[str, ...]
    types: tuple[str, ...]
    frequency_hz: float = 0.0

    @property
    def valid(self) -> bool:
        return all(t in FORMATS for t in self.types)

    @property
    def layout(self) -> struct.Struct:
        return struct.Struct(">B" + "".join(FORMATS[t] for t in self.types))

    def types_payload(self) -> bytes:
        return bytes([self.recipe_id if self.valid else 0]) + ",".join(self.types).encode()


def parse_output_setup(payload: bytes, recipe_id: int) -> Recipe:
    """'O' request (v2): double frequency, then comma-separated names."""
    (frequency,) = struct.unpack_from(">d", payload)
    names = tuple(n for n in payload[8:].decode(errors="replace").split(",") if n)
    return Recipe(recipe_id, names, tuple(OUTPUT_TYPES.get(n, "NOT_FOUND") for n in names), frequency)


def parse_input_setup(payload: bytes, recipe_id: int, in_use: set[str]) -> Recipe:
    """'I' request: comma-separated names; a variable another connection owns is IN_USE."""
    names = tuple(n for n in payload.decode(errors="replace").split(",") if n)
    return Recipe(recipe_id, names, tuple("IN_USE" if n in in_use else INPUT_TYPES.get(n, "NOT_FOUND") for n in names))


def pack_outputs(recipe: Recipe, values: dict[str, object]) -> bytes:
    """A data package with `values` (scalars or sequences) in the recipe's order."""
    flat: list = []
    for name, kind in zip(recipe.names, recipe.types):
        value = values[name]
        if kind in WIDTHS:
            flat.extend(value)
        else:
            flat.append(value)
    return package(DATA_PACKAGE, recipe.layout.pack(recipe.recipe_id, *flat))


def unpack_inputs(recipe: Recipe, payload: bytes) -> dict[str, object]:
    """The input variables a client's data package writes (payload after the type byte, recipe id first)."""
    fields = recipe.layout.unpack_from(payload)[1:]
    out, i = {}, 0
    for name, kind in zip(recipe.names, recipe.types):
        width = WIDTHS.get(kind, 1)
        out[name] = fields[i:i + width] if width > 1 else fields[i]
        i += width
    return out

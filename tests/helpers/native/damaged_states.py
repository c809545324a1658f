"""Serialized FMU states damaged on their way back, fed to an FMU's
fmi2DeSerializeFMUstate and fmi2SetFMUstate (run by tests/fmi/test_fmus.py in a process of
its own, so that a crash fails the test instead of taking pytest down).

    python damaged_states.py PLANT.fmu CONTROLLER.fmu

For each FMU: a state serialized mid-flight, then every single byte of it flipped in
turn, the bytes cut short by one, by half and to nothing, one byte too many, and
random bytes of the same length; for the native controller also bytes written to
match their checksum (FNV-1a, computed here) whose Riccati solver claims an order of
100000 or 3e9 held steps, and for the pythonfmu FMUs bytes written to match their checksum (BLAKE2b,
computed here) whose state sets the mass to -1. Prints one JSON line: per FMU, how many damaged copies were restored (must
be 0), the messages of the refusals by kind, and whether the instance, after all of
them, restores the undamaged bytes and continues bit for bit.
"""
from __future__ import annotations

import hashlib
import json
import pickle
import random
import struct
import sys

from fmpy.fmi1 import FMICallException

from quad_fmu.fmi.instance import FmuInstance

TUNED = {"feedforward": True, "observer_gain": 0.5, "thrust_floor": 0.2, "limiter": True,
         "governor": True, "rotor_limits": True}
CASES = (("plant", {"tau_motor": 0.02, "rotor_limits": True}, {"u1": 0.6, "u2": 1e-3}),
         ("controller", TUNED, {"x_ref": 1.0, "z_ref": 0.5}))


def damaged_copies(blob: bytes, rng: random.Random):
    """(kind, bytes): every byte flipped, cut short, too long, random."""
    for k in range(len(blob)):
        b = bytearray(blob)
        b[k] ^= 0xFF
        yield "flipped byte", bytes(b)
    yield "one byte short", blob[:-1]
    yield "half", blob[:len(blob) // 2]
    yield "empty", b""
    yield "one byte too many", blob + b"\0"
    for _ in range(20):
        yield "random", bytes(rng.getrandbits(8) for _ in range(len(blob)))


#: The native header: magic, version, size, variable count (4 unsigned), the model
#: identifier (16 chars), then the checksum (unsigned 64 bits) of the state behind it.
NATIVE_MAGIC = struct.pack("<I", 0x554D4651)
NATIVE_HEADER = 40


def fnv1a(data: bytes) -> int:
    h = 0xCBF29CE484222325
    for byte in data:
        h = ((h ^ byte) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def forged_riccati_order(blob: bytes) -> bytes | None:
    """The native controller's bytes with the Riccati solver's (n, m) = (12, 4), the one
    such pair of ints in the state, set to (100000, 4) and the checksum rewritten;
    None if the bytes are not a native controller's."""
    if not blob.startswith(NATIVE_MAGIC):
        return None
    at = [k for k in range(NATIVE_HEADER, len(blob) - 8, 4)
          if struct.unpack_from("<ii", blob, k) == (12, 4)]
    if len(at) != 1:
        return None
    b = bytearray(blob)
    struct.pack_into("<i", b, at[0], 100000)
    struct.pack_into("<Q", b, NATIVE_HEADER - 8, fnv1a(bytes(b[NATIVE_HEADER:])))
    return bytes(b)


#: The pythonfmu format: this head, the BLAKE2b-128 digest of the pickle, the pickle.
PYTHON_MAGIC = b"quad-fmu state 4\n"


def forged_mass(blob: bytes, slave: str) -> bytes | None:
    """pythonfmu bytes that pass the checksum, of a state whose mass m is -1 (its
    restore fails in the build, after the values were read); None if not pythonfmu's."""
    if not blob.startswith(PYTHON_MAGIC):
        return None
    payload = pickle.dumps({"slave": slave, "values": {"m": -1.0}, "initialized": True,
                            "core": None})
    return PYTHON_MAGIC + hashlib.blake2b(payload, digest_size=16).digest() + payload


def held_steps_read_past_int(fmu: FmuInstance, blob: bytes) -> int | None:
    """A native controller's state whose held_steps value is 3e9 (values[] follows the
    4-byte tag and its padding), checksum rewritten, restored: what fmi2GetInteger
    reads (saturated: 2^31 - 1). None for other bytes."""
    if not blob.startswith(NATIVE_MAGIC):
        return None
    vr = fmu.vars["held_steps"].valueReference
    b = bytearray(blob)
    at = NATIVE_HEADER + 8 + 8 * vr
    if struct.unpack_from("<d", b, at)[0] != fmu.get_int(["held_steps"])[0]:
        return None
    struct.pack_into("<d", b, at, 3e9)
    struct.pack_into("<Q", b, NATIVE_HEADER - 8, fnv1a(bytes(b[NATIVE_HEADER:])))
    state = fmu.fmu.deSerializeFMUstate(bytes(b))
    fmu.fmu.setFMUstate(state)
    fmu.fmu.freeFMUstate(state)
    return fmu.get_int(["held_steps"])[0]


def restore(fmu: FmuInstance, blob: bytes) -> str | None:
    """None if the bytes were restored, else the refusal's message."""
    mark = fmu.logged
    state = None
    try:
        state = fmu.fmu.deSerializeFMUstate(blob)
        fmu.fmu.setFMUstate(state)
    except FMICallException:
        return fmu.messages_since(mark) or "(no message)"
    finally:
        if state is not None:
            fmu.fmu.freeFMUstate(state)
    return None


def main(paths: dict) -> dict:
    rng = random.Random(1)
    out = {}
    for role, parameters, inputs in CASES:
        with FmuInstance(paths[role], role=role, keep_messages=5) as fmu:
            fmu.initialize(0.0, parameters)
            fmu.set(**inputs)
            for k in range(10):
                fmu.step(0.01 * k, 0.01)
            state = fmu.fmu.getFMUstate()
            blob = bytes(fmu.fmu.serializeFMUstate(state))
            fmu.fmu.freeFMUstate(state)
            fmu.step(0.1, 0.01)
            want = fmu.get(fmu.real_outputs).tolist()
            restored, messages = 0, {}
            copies = list(damaged_copies(blob, rng))
            forged = forged_mass(blob, fmu.md.coSimulation.modelIdentifier)
            if forged is None and role == "controller":
                forged = forged_riccati_order(blob)
            if forged is not None:
                copies.append(("forged", forged))
            mass = fmu.get(["m"]).tolist()
            for kind, damaged in copies:
                message = restore(fmu, damaged)
                if message is None:
                    restored += 1
                else:
                    messages.setdefault(kind, set()).add(message.strip())
            mass_kept = fmu.get(["m"]).tolist() == mass
            counter = held_steps_read_past_int(fmu, blob) if role == "controller" else None
            refused_clean = restore(fmu, blob)
            fmu.step(0.1, 0.01)
            out[role] = {"bytes": len(blob), "restored": restored,
                         "messages": {k: sorted(v)[:3] for k, v in messages.items()},
                         "native": blob.startswith(NATIVE_MAGIC),
                         "mass_kept": mass_kept, "held_steps_3e9_reads": counter,
                         "undamaged_refused": refused_clean,
                         "continues": fmu.get(fmu.real_outputs).tolist() == want}
    return out


if __name__ == "__main__":
    print(json.dumps(main({"plant": sys.argv[1], "controller": sys.argv[2]})))

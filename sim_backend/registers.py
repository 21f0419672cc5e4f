"""Register memory of one emulated servo and the control table's access rules.

:class:`RegisterFile` is the byte image of a model's control table: fields by name,
little-endian encoding (clamped to the field's width), factory defaults, Indirect
Address/Data redirection, READ of any in-table range (reserved bytes read 0), and the
decoding of a WRITE block into whole fields with the table's rules (a byte of no field or
a read-only field → ACCESS, a part of a multi-byte field → DATA_LENGTH, a value outside
the documented range → DATA_RANGE). What a value *means* is not its business.
"""

from __future__ import annotations

import functools
import logging
import re
import struct
from collections.abc import Callable, Iterable

from foveate.drivers.control_tables import Access, Area, ErrorNumber, Field, ModelSpec
from foveate.sim_backend.firmware_errors import ServoError

logger = logging.getLogger(__name__)

__all__ = ["RegisterFile", "unit_value"]

_INDIRECT_DATA = "indirect_data_"
_FLOAT_RE = re.compile(r"[-+]?\d+(?:\.\d+)?")
#: Little-endian struct of a field by (size, signed).
_STRUCTS = {
    (size, signed): struct.Struct("<" + (code.lower() if signed else code))
    for size, code in ((1, "B"), (2, "H"), (4, "I"))
    for signed in (False, True)
}


def unit_value(field: Field | None, default: float) -> float:
    """First number in the field's unit text (e.g. "2.69 mA" → 2.69), else ``default``."""
    if field is None or not field.unit:
        return default
    return _unit_number(field.unit, default)


@functools.lru_cache(maxsize=512)
def _unit_number(unit: str, default: float) -> float:
    m = _FLOAT_RE.search(unit)
    if m is None:
        return default
    value = float(m.group(0))
    return value if value > 0 else default


class RegisterFile:
    """The control-table memory of one servo of ``model``, at its factory defaults."""

    def __init__(self, model: ModelSpec) -> None:
        self.model = model
        self.fields = {f.name: f for f in model.fields}
        self.mem = bytearray(model.table_size)
        # Per field, precomputed once: its struct's unpack / pack and the clamp bounds of
        # :meth:`encode` (the register file is read and written on every request).
        self._readers: dict[str, tuple[Callable[[bytearray, int], tuple[int]], int]] = {}
        self._writers: dict[str, tuple[Callable[..., None], int, int, int, bool]] = {}
        for f in model.fields:
            st = _STRUCTS[(f.size, f.signed)]
            bits = 8 * f.size
            lo, hi = (
                (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if f.signed else (0, (1 << bits) - 1)
            )
            self._readers[f.name] = (st.unpack_from, f.address)
            self._writers[f.name] = (st.pack_into, f.address, lo, hi, f.signed)
        self._indirect = self._build_indirect_map()
        # byte range holding Indirect Data (empty if none): reads/writes outside skip it
        self._indirect_lo = min(self._indirect, default=0)
        self._indirect_hi = max(self._indirect, default=-1) + 1
        self.fill_defaults(keep=())

    # -- fields ----------------------------------------------------------------------

    def byte_reader(self, name: str, default: int) -> Callable[[], int]:
        """A function of no argument that returns :meth:`get_or` ``(name, default)``: an
        index into the memory for a one-byte unsigned field (most flags and modes), which
        is what the firmware model reads several times per request."""
        f = self.fields.get(name)
        if f is None:
            return lambda: default
        mem = self.mem
        if f.size == 1 and not f.signed:
            address = f.address
            return lambda: mem[address]
        unpack, address = self._readers[name]
        return lambda: unpack(mem, address)[0]

    def has(self, name: str) -> bool:
        """Whether the model's table has the field ``name``."""
        return name in self.fields

    def get(self, name: str) -> int:
        """Value of field ``name`` (signed where the field is)."""
        unpack, address = self._readers[name]
        return unpack(self.mem, address)[0]

    def get_or(self, name: str, default: int) -> int:
        """Value of field ``name``, or ``default`` if the model has no such field."""
        reader = self._readers.get(name)
        if reader is None:
            return default
        return reader[0](self.mem, reader[1])[0]

    def setter(self, name: str) -> Callable[[int], None]:
        """A function that does :meth:`set_if` ``(name, value)`` (bound once)."""
        writer = self._writers.get(name)
        if writer is None:
            return lambda value: None
        store = self._store
        return lambda value: store(writer, value)

    def set(self, name: str, value: int) -> None:
        """Store ``value`` in field ``name`` (clamped to its width, see :meth:`encode`)."""
        self._store(self._writers[name], value)

    def set_if(self, name: str, value: int) -> None:
        """:meth:`set` if the model has the field."""
        writer = self._writers.get(name)
        if writer is not None:
            self._store(writer, value)

    def _store(self, writer: tuple[Callable[..., None], int, int, int, bool], value: int) -> None:
        pack, address, lo, hi, signed = writer
        value = int(value)
        if not signed and value < 0:  # two's complement bit pattern, as :meth:`encode`
            value &= hi
        pack(self.mem, address, lo if value < lo else hi if value > hi else value)

    @staticmethod
    def encode(f: Field, value: int) -> bytes:
        """Little-endian bytes of ``value`` in ``f``; a negative value in an unsigned
        field is its two's complement bit pattern, anything else is clamped to the width."""
        bits = 8 * f.size
        if f.signed:
            lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
        else:
            lo, hi = 0, (1 << bits) - 1
            if value < 0:  # two's complement bit pattern (e.g. -1 in an unsigned byte)
                value &= hi
        value = max(lo, min(hi, int(value)))
        return value.to_bytes(f.size, "little", signed=f.signed)

    def fill_defaults(self, keep: Iterable[str]) -> None:
        """Every field to its factory default (model number and firmware from the model),
        except the fields named in ``keep``."""
        saved = {n: self.get(n) for n in keep if n in self.fields}
        for f in self.model.fields:
            self.set(f.name, f.default if f.default is not None else 0)
        self.set_if("model_number", self.model.model_number)
        self.set_if("firmware_version", self.model.firmware_version)
        for n, v in saved.items():
            self.set(n, v)

    def values_in(self, area: Area) -> dict[str, int]:
        """The values of every field of ``area``."""
        return {f.name: self.get(f.name) for f in self.model.fields if f.area == area}

    def touches_indirect(self, address: int, length: int) -> bool:
        """Whether the byte range ``[address, address + length)`` overlaps Indirect Data."""
        return address < self._indirect_hi and address + length > self._indirect_lo

    # -- errors ----------------------------------------------------------------------

    def error(self, kind: ErrorNumber, text: str) -> ServoError:
        """A :class:`ServoError` naming this servo (its ID register) and model."""
        return ServoError(kind, f"servo {self.get('id')} ({self.model.name}): {text}")

    # -- READ ------------------------------------------------------------------------

    def check_read(self, address: int, length: int) -> None:
        """Refuse (ACCESS) a READ range outside the table, or of length 0."""
        if length <= 0 or address < 0 or address + length > len(self.mem):
            raise self.error(
                ErrorNumber.ACCESS,
                f"read {address}+{length} is outside the control table (size {len(self.mem)})",
            )

    def read(self, address: int, length: int) -> bytes:
        """``length`` bytes from ``address``, Indirect Data read through its address.

        A range outside the table (or of length 0) is refused with ACCESS.
        """
        self.check_read(address, length)
        return self.read_checked(address, length)

    def read_checked(self, address: int, length: int) -> bytes:
        """:meth:`read` of a range :meth:`check_read` has accepted."""
        mem = self.mem
        if address >= self._indirect_hi or address + length <= self._indirect_lo:
            return bytes(mem[address : address + length])
        out = bytearray(mem[address : address + length])
        if self._indirect:
            for i in range(length):
                target = self._indirect_target(address + i)
                if target is not None:
                    out[i] = mem[target] if 0 <= target < len(mem) else 0
        return bytes(out)

    # -- WRITE -----------------------------------------------------------------------

    def decode_write(self, address: int, data: bytes) -> dict[str, int]:
        """The field values a WRITE of ``data`` at ``address`` would store (nothing stored).

        Indirect Data bytes are redirected to their target addresses first.
        """
        if not data:
            raise self.error(ErrorNumber.DATA_LENGTH, f"empty write at {address}")
        if address < 0 or address + len(data) > len(self.mem):
            raise self.error(
                ErrorNumber.ACCESS,
                f"write {address}+{len(data)} is outside the control table (size {len(self.mem)})",
            )
        values: dict[str, int] = {}
        for addr, chunk in self._resolve_indirect(address, data):
            for f in self._fields_of_block(addr, len(chunk)):
                off = f.address - addr
                values[f.name] = int.from_bytes(
                    chunk[off : off + f.size], "little", signed=f.signed
                )
        return values

    def check_access(self, values: dict[str, int], eeprom_locked_because: str | None) -> None:
        """Refuse (ACCESS) a write of a read-only field, or of an EEPROM field while the
        EEPROM is locked (``eeprom_locked_because`` says why; ``None``: unlocked)."""
        for name in values:
            f = self.fields[name]
            if f.access != Access.RW:
                raise self.error(ErrorNumber.ACCESS, f"{name} is read-only")
            if f.area == Area.EEPROM and eeprom_locked_because is not None:
                raise self.error(
                    ErrorNumber.ACCESS, f"{name} is in EEPROM and {eeprom_locked_because}"
                )

    def check_range(self, name: str, value: int) -> None:
        """Refuse (DATA_RANGE) a value outside the field's documented static range."""
        f = self.fields[name]
        if f.minimum is not None and value < f.minimum:
            raise self.error(ErrorNumber.DATA_RANGE, f"{name}={value} below {f.minimum}")
        if f.maximum is not None and value > f.maximum:
            raise self.error(ErrorNumber.DATA_RANGE, f"{name}={value} above {f.maximum}")

    def _fields_of_block(self, address: int, length: int) -> list[Field]:
        end = address + length
        if length <= 0:
            raise self.error(ErrorNumber.DATA_LENGTH, f"write of {length} bytes at {address}")
        if address < 0 or end > len(self.mem):
            raise self.error(
                ErrorNumber.ACCESS,
                f"write {address}+{length} is outside the control table (size {len(self.mem)})",
            )
        fields: list[Field] = []
        a = address
        while a < end:
            f = self.model.covering(a)
            if f is None:
                raise self.error(ErrorNumber.ACCESS, f"address {a} is not defined")
            if f.address < address or f.address + f.size > end:
                raise self.error(
                    ErrorNumber.DATA_LENGTH,
                    f"write {address}+{length} covers only part of {f.name} ({f.address}+{f.size})",
                )
            fields.append(f)
            a = f.address + f.size
        return fields

    # -- indirect addressing ---------------------------------------------------------

    def _build_indirect_map(self) -> dict[int, Field]:
        """Byte address of each Indirect Data field → its Indirect Address field."""
        out: dict[int, Field] = {}
        for f in self.model.fields:
            if f.name.startswith(_INDIRECT_DATA):
                a = self.fields.get("indirect_address_" + f.name[len(_INDIRECT_DATA) :])
                if a is not None:
                    for i in range(f.size):
                        out[f.address + i] = a
        return out

    def _indirect_target(self, address: int) -> int | None:
        a = self._indirect.get(address)
        if a is None:
            return None
        return self.get(a.name)

    def _resolve_indirect(self, address: int, data: bytes) -> list[tuple[int, bytes]]:
        """Split a write into direct blocks, following Indirect Data redirections."""
        if address >= self._indirect_hi or address + len(data) <= self._indirect_lo:
            return [(address, bytes(data))]
        blocks: list[tuple[int, bytearray]] = []
        for i, byte in enumerate(data):
            a = address + i
            target = self._indirect_target(a)
            dest = target if target is not None else a
            if blocks and blocks[-1][0] + len(blocks[-1][1]) == dest:
                blocks[-1][1].append(byte)
            else:
                blocks.append((dest, bytearray((byte,))))
        return [(a, bytes(b)) for a, b in blocks]

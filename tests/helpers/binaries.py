"""What a shared library exports and which libraries it needs, read from the file.

For the native FMUs' binaries of the platforms these tests cannot run: a Mach-O 64
dylib (darwin64) and a PE32+ DLL (win64). Only the parts of the formats needed for
that are read (Mach-O: the header, LC_SYMTAB, the dylib load commands, the minimum macOS; PE: the COFF
and optional headers, the section table, the export and import directories).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass


@dataclass
class Library:
    format: str          #: "Mach-O" or "PE"
    machine: str         #: "x86_64"
    kind: str            #: "dylib" or "dll"
    exports: set[str]    #: defined external symbols (Mach-O: without the leading "_")
    needs: list[str]     #: libraries loaded at run time
    min_os: tuple | None = None   #: Mach-O: the oldest macOS it loads on, (major, minor)


MH_MAGIC_64 = 0xFEEDFACF
CPU_TYPE_X86_64 = 0x01000007
MH_DYLIB = 6
LC_SYMTAB, LC_LOAD_DYLIB, LC_LOAD_WEAK_DYLIB, LC_REEXPORT_DYLIB = 0x2, 0xC, 0x80000018, \
    0x8000001F
LC_VERSION_MIN_MACOSX, LC_BUILD_VERSION = 0x24, 0x32    # version: xxxx.yy.zz nibbles
N_EXT, N_TYPE, N_SECT = 0x01, 0x0E, 0x0E


def read_macho(data: bytes) -> Library:
    magic, cputype, _, filetype, ncmds, _, _, _ = struct.unpack_from("<IiiIIIII", data, 0)
    if magic != MH_MAGIC_64:
        raise ValueError(f"not a 64-bit little-endian Mach-O file (magic {magic:#x})")
    exports, needs, min_os = set(), [], None
    offset = 32
    for _ in range(ncmds):
        cmd, size = struct.unpack_from("<II", data, offset)
        if cmd == LC_SYMTAB:
            symoff, nsyms, stroff, _ = struct.unpack_from("<IIII", data, offset + 8)
            for i in range(nsyms):
                strx, ntype, _, _, _ = struct.unpack_from("<IBBHQ", data, symoff + 16 * i)
                if ntype & N_EXT and (ntype & N_TYPE) == N_SECT:
                    end = data.index(b"\0", stroff + strx)
                    exports.add(data[stroff + strx:end].decode().removeprefix("_"))
        elif cmd in (LC_VERSION_MIN_MACOSX, LC_BUILD_VERSION):
            # LC_VERSION_MIN_MACOSX: version, sdk; LC_BUILD_VERSION: platform, minos, ...
            version, = struct.unpack_from("<I", data, offset + (8 if cmd == 0x24 else 12))
            min_os = (version >> 16, (version >> 8) & 0xFF)
        elif cmd in (LC_LOAD_DYLIB, LC_LOAD_WEAK_DYLIB, LC_REEXPORT_DYLIB):
            name_offset, = struct.unpack_from("<I", data, offset + 8)
            end = data.index(b"\0", offset + name_offset)
            needs.append(data[offset + name_offset:end].decode())
        offset += size
    return Library("Mach-O", "x86_64" if cputype == CPU_TYPE_X86_64 else hex(cputype),
                   "dylib" if filetype == MH_DYLIB else str(filetype), exports, needs,
                   min_os)


def read_pe(data: bytes) -> Library:
    if data[:2] != b"MZ":
        raise ValueError("not a PE file (no MZ header)")
    pe, = struct.unpack_from("<I", data, 0x3C)
    if data[pe:pe + 4] != b"PE\0\0":
        raise ValueError("not a PE file (no PE signature)")
    machine, nsections, _, _, _, opt_size, characteristics = struct.unpack_from(
        "<HHIIIHH", data, pe + 4)
    opt = pe + 24
    if struct.unpack_from("<H", data, opt)[0] != 0x20B:
        raise ValueError("not a PE32+ (64-bit) file")
    directories = opt + 112                          # PE32+: the data directories
    export_rva, _ = struct.unpack_from("<II", data, directories)
    import_rva, _ = struct.unpack_from("<II", data, directories + 8)
    sections = []
    for i in range(nsections):
        _, vsize, vaddr, raw_size, raw_ptr = struct.unpack_from(
            "<8sIIII", data, opt + opt_size + 40 * i)
        sections.append((vaddr, max(vsize, raw_size), raw_ptr))

    def at(rva: int) -> int:
        for vaddr, size, raw in sections:
            if vaddr <= rva < vaddr + size:
                return raw + rva - vaddr
        raise ValueError(f"RVA {rva:#x} is in no section")

    def string(rva: int) -> str:
        start = at(rva)
        return data[start:data.index(b"\0", start)].decode()

    exports = set()
    if export_rva:
        # IMAGE_EXPORT_DIRECTORY: NumberOfNames at 24, AddressOfNames at 32
        n_names, = struct.unpack_from("<I", data, at(export_rva) + 24)
        names = at(struct.unpack_from("<I", data, at(export_rva) + 32)[0])
        exports = {string(struct.unpack_from("<I", data, names + 4 * i)[0])
                   for i in range(n_names)}
    needs = []
    if import_rva:
        entry = at(import_rva)
        while True:
            lookup, _, _, name_rva, thunk = struct.unpack_from("<IIIII", data, entry)
            if not (lookup or name_rva or thunk):
                break
            needs.append(string(name_rva))
            entry += 20
    return Library("PE", "x86_64" if machine == 0x8664 else hex(machine),
                   "dll" if characteristics & 0x2000 else "exe", exports, needs)

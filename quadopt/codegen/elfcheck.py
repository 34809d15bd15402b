"""A cheap sanity check that a file is a complete shared library this process can load.

``dlopen`` maps a library's segments straight from the file: a library cut short (a full disk, a
killed copy) maps pages past the end of the file, and touching them kills the process with SIGBUS;
a file of the wrong kind fails in the loader. The compile cache checks its content hash first (see
:mod:`quadopt.codegen.cache`); this check adds what a hash cannot know: that the bytes are an ELF
shared object for this machine (class, byte order, architecture of the running interpreter) whose
program headers, loadable segments and section headers all lie inside the file.

Only the ELF header and the program header table are read (a few hundred bytes). On platforms that
do not use ELF (macOS, Windows) :func:`check_shared_library` only checks that the file is not empty.
"""

from __future__ import annotations

import os
import struct
import sys
from functools import lru_cache

__all__ = ["check_shared_library", "uses_elf"]

_ELF_MAGIC = b"\x7fELF"
_ET_DYN = 3
_PT_LOAD = 1


def uses_elf() -> bool:
    """True where shared libraries are ELF files (Linux and the BSDs)."""
    return sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd"))


@lru_cache(maxsize=1)
def _host_ident() -> tuple[int, int, int] | None:
    """(EI_CLASS, EI_DATA, e_machine) of the running interpreter, None if it cannot be read."""
    for exe in ("/proc/self/exe", sys.executable):
        try:
            with open(exe, "rb") as fh:
                head = fh.read(20)
        except OSError:
            continue
        if len(head) == 20 and head[:4] == _ELF_MAGIC:
            order = "<" if head[5] == 1 else ">"
            return head[4], head[5], struct.unpack(order + "H", head[18:20])[0]
    return None


def check_shared_library(path: str | os.PathLike) -> str | None:
    """None if ``path`` looks like a complete shared library for this process, else the reason
    (one short phrase, e.g. ``"segment 2 ends at byte 90456, the file has 45228"``)."""
    try:
        size = os.path.getsize(path)
        with open(path, "rb") as fh:
            head = fh.read(64)
            if size == 0:
                return "the file is empty"
            if not uses_elf():
                return None
            if len(head) < 52 or head[:4] != _ELF_MAGIC:
                return "not an ELF file"
            ei_class, ei_data = head[4], head[5]
            if ei_class not in (1, 2) or ei_data not in (1, 2):
                return "a malformed ELF header"
            host = _host_ident()
            if host is not None and (ei_class, ei_data) != host[:2]:
                return "an ELF file for another word size or byte order"
            order = "<" if ei_data == 1 else ">"
            if ei_class == 2:
                if len(head) < 64:
                    return "a truncated ELF header"
                e_type, e_machine = struct.unpack(order + "HH", head[16:20])
                e_phoff, e_shoff = struct.unpack(order + "QQ", head[32:48])
                e_phentsize, e_phnum, e_shentsize, e_shnum = struct.unpack(order + "HHHH", head[54:62])
                ph_fmt, ph_off, ph_filesz = order + "IIQQQQ", 2, 5
            else:
                e_type, e_machine = struct.unpack(order + "HH", head[16:20])
                e_phoff, e_shoff = struct.unpack(order + "II", head[28:36])
                e_phentsize, e_phnum, e_shentsize, e_shnum = struct.unpack(order + "HHHH", head[42:50])
                ph_fmt, ph_off, ph_filesz = order + "IIIIII", 1, 4
            if e_type != _ET_DYN:
                return "an ELF file that is not a shared object"
            if host is not None and e_machine != host[2]:
                return f"an ELF file for another architecture (e_machine {e_machine}, this process {host[2]})"
            if e_phoff + e_phnum * e_phentsize > size:
                return f"the program headers end past the end of the file ({size} bytes)"
            if e_shoff + e_shnum * e_shentsize > size:
                return f"the section headers end at byte {e_shoff + e_shnum * e_shentsize}, the file has {size}"
            need = struct.calcsize(ph_fmt)
            if e_phnum == 0 or e_phentsize < need:
                return "no program headers"
            fh.seek(e_phoff)
            table = fh.read(e_phnum * e_phentsize)
    except OSError as exc:
        return f"unreadable ({exc.strerror or exc})"
    for i in range(e_phnum):
        fields = struct.unpack_from(ph_fmt, table, i * e_phentsize)
        p_type, p_offset, p_filesz = fields[0], fields[ph_off], fields[ph_filesz]
        if p_type == _PT_LOAD and p_offset + p_filesz > size:
            return f"segment {i} ends at byte {p_offset + p_filesz}, the file has {size}"
    return None

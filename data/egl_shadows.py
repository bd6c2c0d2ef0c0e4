"""Per-frame shadows for pybullet's EGL renderer plugin.

pybullet 3.2.x ignores ``getCameraImage(shadow=...)`` under the EGL plugin (bullet3 issue
#4454): the plugin's ``GLInstancingRenderer`` renders a 2048x2048 shadow map before every
frame, governed by one process-global C variable of the plugin, ``bool useShadowMap``
(``GLInstancingRenderer.cpp``). On Mesa's llvmpipe that pass is most of a frame, whatever the
image size (docs/decisions.md, "Shadows off by default").

:class:`EglShadowSwitch` finds that variable in the loaded plugin and sets it before each
EGL frame, so :class:`vlink.data.render.Light`'s ``shadow`` means the same for both
renderers. Its address is the plugin's load bias (the start of the mapping of the plugin
file that holds its first ``PT_LOAD`` segment, from ``/proc/self/maps``) plus the symbol's
value in the file's ELF symbol table (``.symtab``; the PyPI wheels are not stripped). The
switch is taken only if the symbol is a 1-byte data object whose byte reads 0 or 1 (a
``bool``); otherwise :attr:`EglShadowSwitch.available` is False and EGL frames keep the
plugin's shadows, as without the switch: the documented fallback.

The variable is per process, shared by every EGL client of the process; pybullet calls
are synchronous, so setting it right before each ``getCameraImage`` makes it per frame.
pybullet unloads the plugin with its last client and loads it afresh (elsewhere, its
state new) with the next, so a switch is found for each client right after it loads the
plugin (:func:`vlink.data.render.connect`) and is used with that client only. (Keeping
the plugin loaded instead would carry its GL state from one client to the next, and the
next client's images would differ.)
"""

from __future__ import annotations

import ctypes
import os
import struct
from functools import cache

#: The plugin's global that turns its shadow-map pass on and off.
SYMBOL = b"useShadowMap"

_SHT_SYMTAB, _STT_OBJECT, _PT_LOAD = 2, 1, 1


@cache
def elf_symbol(path: str, name: bytes) -> tuple[int, int] | None:
    """``(st_value, st_size)`` of data symbol ``name`` in the ``.symtab`` of a 64-bit
    little-endian ELF file, or None (not such a file, stripped, or no such symbol)."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError:
        return None
    if data[:6] != b"\x7fELF\x02\x01":  # 64-bit, little-endian
        return None
    (shoff,) = struct.unpack_from("<Q", data, 0x28)
    shentsize, shnum = struct.unpack_from("<HH", data, 0x3A)
    sections = [
        struct.unpack_from("<IIQQQQIIQQ", data, shoff + i * shentsize) for i in range(shnum)
    ]
    for sh in sections:
        if sh[1] != _SHT_SYMTAB:
            continue
        sym_off, sym_size, strtab = sh[4], sh[5], sections[sh[6]]
        str_off = strtab[4]
        for k in range(0, sym_size, 24):
            st_name, st_info, _, _, st_value, st_size = struct.unpack_from(
                "<IBBHQQ", data, sym_off + k
            )
            end = data.index(b"\0", str_off + st_name)
            if data[str_off + st_name : end] == name and st_info & 0xF == _STT_OBJECT:
                return st_value, st_size
    return None


@cache
def first_load_vaddr(path: str) -> int | None:
    """``p_vaddr`` of the ELF file's ``PT_LOAD`` segment at file offset 0, or None."""
    with open(path, "rb") as f:
        head = f.read(64)
        (phoff,) = struct.unpack_from("<Q", head, 0x20)
        phentsize, phnum = struct.unpack_from("<HH", head, 0x36)
        f.seek(phoff)
        table = f.read(phentsize * phnum)
    for i in range(phnum):
        p_type, _, p_offset, p_vaddr = struct.unpack_from("<IIQQ", table, i * phentsize)
        if p_type == _PT_LOAD and p_offset == 0:
            return p_vaddr
    return None


def mapped_base(path: str, maps: str = "/proc/self/maps") -> int | None:
    """Start address of this process's mapping of ``path`` at file offset 0, or None."""
    real = os.path.realpath(path)
    try:
        with open(maps) as f:
            for line in f:
                parts = line.split(maxsplit=5)
                if len(parts) == 6 and parts[5].strip() == real and int(parts[2], 16) == 0:
                    return int(parts[0].split("-")[0], 16)
    except OSError:
        return None
    return None


class EglShadowSwitch:
    """The loaded EGL plugin's ``useShadowMap`` (module docstring); find it after each load."""

    def __init__(self, plugin_path: str) -> None:
        self._flag: ctypes.c_bool | None = None
        sym = elf_symbol(plugin_path, SYMBOL)
        base = mapped_base(plugin_path) if sym is not None and sym[1] == 1 else None
        vaddr = first_load_vaddr(plugin_path) if base is not None else None
        if sym is None or base is None or vaddr is None:
            return
        flag = ctypes.c_bool.from_address(base - vaddr + sym[0])
        if ctypes.c_uint8.from_address(ctypes.addressof(flag)).value in (0, 1):
            self._flag = flag

    @property
    def available(self) -> bool:
        return self._flag is not None

    def set(self, shadow: bool) -> None:
        """Shadow-map pass on or off for the next EGL frames (no-op when unavailable)."""
        if self._flag is not None:
            self._flag.value = bool(shadow)

#!/usr/bin/env python3
"""Flash and RAM use of an ESP32-C3 firmware ELF, from its section headers (no binutils needed).

Flash: the sections the image carries (code, read-only data, and the initial values of RAM
code and data). RAM: what the program places in SRAM statically (RAM code, data, .bss, which
holds the heap esp-alloc is given there too) and the reclaimed bootloader RAM used as heap;
the linker script gives the rest of the SRAM to the stack. The C3 has 4 MB of flash (on the
usual modules) and 400 KB of SRAM, of which 16 KB serve the flash cache.
"""
import struct
import sys

FLASH_BYTES = 4 * 1024 * 1024
SRAM_BYTES = 400 * 1024
# esp-hal's linker script: dummies that only reserve address space (not in the image, not used).
DUMMIES = {".rwdata_dummy", ".rotext_dummy"}
IRAM = (0x4037C000, 0x403E0000)
DRAM = (0x3FC80000, 0x3FCE0000)


def sections(path):
    data = open(path, "rb").read()
    if data[:4] != b"\x7fELF" or data[4] != 1:
        sys.exit(f"{path}: not a 32-bit ELF")
    shoff, = struct.unpack_from("<I", data, 0x20)
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", data, 0x2E)
    headers = [struct.unpack_from("<IIIIIIIIII", data, shoff + i * shentsize) for i in range(shnum)]
    strtab = headers[shstrndx]
    for name, kind, flags, addr, _off, size, *_ in headers:
        end = data.index(b"\0", strtab[4] + name)
        yield data[strtab[4] + name:end].decode(), kind, flags, addr, size


def main(path):
    flash = static_ram = stack = 0
    for name, kind, flags, addr, size in sections(path):
        if not flags & 0x2 or name in DUMMIES or size == 0:  # SHF_ALLOC
            continue
        in_ram = IRAM[0] <= addr < IRAM[1] or DRAM[0] <= addr < DRAM[1]
        if kind != 8:  # not SHT_NOBITS: carried in the image
            flash += size
        if name == ".stack":
            stack += size
        elif in_ram:
            static_ram += size
    print(f"flash: {flash} bytes ({flash / 1024:.0f} KiB, {100 * flash / FLASH_BYTES:.1f} % of 4 MB)")
    print(f"RAM:   {static_ram} bytes static incl. heap ({static_ram / 1024:.0f} KiB, {100 * static_ram / SRAM_BYTES:.1f} % of 400 KB); "
          f"the stack gets the remaining {stack} bytes ({stack / 1024:.0f} KiB)")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "target/riscv32imc-unknown-none-elf/release/quaid-firmware")

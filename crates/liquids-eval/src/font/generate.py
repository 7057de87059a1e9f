#!/usr/bin/env python3
"""Generates the embedded glyph atlas `dejavu-sans-13.bin` (ASCII 32..126) from DejaVu Sans.

Run once, from this folder (needs Python 3 with PIL/Pillow and the DejaVu fonts installed,
e.g. Debian's fonts-dejavu-core):

    python3 generate.py /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf 13 dejavu-sans-13.bin

Format (little-endian), read by `font.rs`:
    b"LQFT", version u8 (1), pixel size u8, ascent u8, descent u8,
    then per character 32..126 in order:
        advance u16 (1/64 pixel), x offset i8 and y offset i8 of the bitmap's top-left corner
        from the pen position on the baseline (y down), width u8, height u8,
        width*height coverage bytes (0..255), row-major.
"""
import struct
import sys

from PIL import ImageFont


def main(ttf, size, out):
    font = ImageFont.truetype(ttf, size)
    ascent, descent = font.getmetrics()
    data = bytearray(b"LQFT")
    data += struct.pack("<BBBB", 1, size, ascent, descent)
    for code in range(32, 127):
        ch = chr(code)
        advance = round(font.getlength(ch) * 64)
        mask, (ox, oy) = font.getmask2(ch, mode="L", anchor="ls")
        w, h = mask.size
        px = bytes(mask) if w and h else b""
        if not any(px):
            w, h, px, ox, oy = 0, 0, b"", 0, 0
        data += struct.pack("<HbbBB", advance, ox, oy, w, h)
        data += px
    with open(out, "wb") as f:
        f.write(data)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3])

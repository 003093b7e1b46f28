"""Just enough PDF reading for tests: the text that matplotlib's PDF backend draws."""

from __future__ import annotations

import re
import zlib

_STREAM = re.compile(rb"stream\r?\n(.*?)\r?\nendstream", re.S)
_TEXT_BLOCK = re.compile(rb"BT(.*?)ET", re.S)
_STRING = re.compile(rb"\((?:\\.|[^\\)])*\)", re.S)


def pdf_text(data: bytes) -> str:
    """The literal strings of every text block, joined per block, blocks separated by '\\n'."""
    lines = []
    for stream in _STREAM.finditer(data):
        try:
            content = zlib.decompress(stream.group(1))
        except zlib.error:
            # a stream whose data ends in "\r" loses that byte to the pattern: decompress
            # what is there (the text operators come long before the end)
            try:
                content = zlib.decompressobj().decompress(stream.group(1) + b"\r")
            except zlib.error:
                continue
        for block in _TEXT_BLOCK.finditer(content):
            parts = [s[1:-1] for s in _STRING.findall(block.group(1))]
            raw = b"".join(parts)
            raw = re.sub(rb"\\(.)", rb"\1", raw, flags=re.S)
            lines.append(raw.decode("latin-1"))
    return "\n".join(lines)


def page_count(data: bytes) -> int:
    return len(re.findall(rb"/Type /Page\b(?!s)", data))

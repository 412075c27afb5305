"""Reproducible archives and identifiers: the same files give the same FMU or SSP, byte for byte.

Every member gets one date (SOURCE_DATE_EPOCH where it is set, the ZIP epoch 1980-01-01 otherwise), one
mode (0644) and one compression; a GUID is a hash of what it identifies, never a clock or a random draw.  So
two builds of the same source and parameters are the same bytes, and `dist/manifest.json`'s SHA-256s show it.
"""
from __future__ import annotations

import hashlib
import os
import re
import time
import uuid
import zipfile
from pathlib import Path
from typing import Iterable, Optional, Tuple, Union

ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)
GUID_ATTRIBUTE = re.compile(r'\bguid="[^"]*"')
DATE_ATTRIBUTE = re.compile(r'\s+generationDateAndTime="[^"]*"')


def build_date() -> Optional[time.struct_time]:
    """The date builds record: SOURCE_DATE_EPOCH (the reproducible-builds convention) or None (record none)."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    if not epoch:
        return None
    try:
        return time.gmtime(max(int(epoch), 315532800))  # the ZIP format starts in 1980
    except (ValueError, OverflowError):
        raise ValueError(f"SOURCE_DATE_EPOCH={epoch!r} is not a count of seconds since 1970") from None


def guid_of(*parts: Union[bytes, str]) -> str:
    """A GUID (braced, UUID form) that is a hash of parts: the same parts, the same GUID."""
    digest = hashlib.sha256()
    for part in parts:
        data = part.encode("utf-8") if isinstance(part, str) else part
        digest.update(len(data).to_bytes(8, "little") + data)
    return "{" + str(uuid.UUID(bytes=digest.digest()[:16], version=4)) + "}"


def without_guid(model_description: Union[bytes, str]) -> str:
    """The model description with its guid and generation date blanked: what a content GUID hashes."""
    text = model_description.decode("utf-8") if isinstance(model_description, bytes) else model_description
    return DATE_ATTRIBUTE.sub("", GUID_ATTRIBUTE.sub('guid=""', text, count=1), count=1)


def with_guid(model_description: Union[bytes, str], guid: str) -> str:
    """The model description with guid and the build date (build_date, or none) in place of pythonfmu's."""
    text = without_guid(model_description).replace('guid=""', f'guid="{guid}"', 1)
    date = build_date()
    if date is not None:
        text = text.replace(f'guid="{guid}"', f'guid="{guid}" generationDateAndTime='
                            f'"{time.strftime("%Y-%m-%dT%H:%M:%SZ", date)}"', 1)
    return text


class Archive:
    """A ZIP written as `name.partial` and renamed into place on success, every member with the same metadata."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.partial = self.path.with_name(self.path.name + ".partial")
        self._zip: Optional[zipfile.ZipFile] = None
        date = build_date()
        self._date: Tuple[int, ...] = tuple(date[:6]) if date is not None else ZIP_EPOCH

    def __enter__(self) -> "Archive":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._zip = zipfile.ZipFile(self.partial, "w", zipfile.ZIP_DEFLATED)
        return self

    def add(self, name: str, data: Union[bytes, str]) -> None:
        """One member from bytes or text (UTF-8)."""
        info = zipfile.ZipInfo(name, date_time=self._date)
        info.compress_type = zipfile.ZIP_DEFLATED
        info.external_attr = 0o100644 << 16
        info.create_system = 3  # Unix, whatever the building machine: the mode above is a Unix mode
        self._zip.writestr(info, data.encode("utf-8") if isinstance(data, str) else data)

    def add_file(self, name: str, path: Path) -> None:
        """One member with the bytes of a file (its own date and mode are not recorded)."""
        self.add(name, Path(path).read_bytes())

    def add_files(self, members: Iterable[Tuple[str, Path]]) -> None:
        """Several members from files, in the order given."""
        for name, path in members:
            self.add_file(name, path)

    def __exit__(self, kind, value, tb) -> None:
        self._zip.close()
        if kind is None:
            os.replace(self.partial, self.path)  # never leave a half-written archive behind
        else:
            self.partial.unlink(missing_ok=True)

"""What ran: the SHA-256 and GUID of an FMU's bytes, as results record them."""
from __future__ import annotations

import hashlib
import io
import re
import zipfile


def fmu_record(data: bytes) -> dict:
    """{"sha256": ..., "guid": ...} of an FMU (the guid of its modelDescription.xml; None for other archives)."""
    guid = None
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            m = re.search(r'\bguid\s*=\s*"([^"]*)"', z.read("modelDescription.xml").decode("utf-8", "replace"))
            guid = m.group(1) if m else None
    except (KeyError, zipfile.BadZipFile):
        pass
    return {"sha256": hashlib.sha256(data).hexdigest(), "guid": guid}

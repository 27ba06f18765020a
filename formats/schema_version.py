"""The ``schema_version: [major, minor]`` check every auscult JSON document shares.

A reader accepts any minor version of the majors it knows (minor versions only add keys) and
refuses a newer major with the advice to upgrade. Every document of ``formats.documents``
follows this rule through :meth:`formats.documents.DocumentSchema.check`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Mapping

    from formats.errors import AuscultError


def check_schema_version(
    doc: Mapping[str, object],
    *,
    supported: tuple[int, int],
    what: str,
    where: str,
    error: type[AuscultError],
    advice: str = "upgrade auscult",
    key: str = "schema_version",
) -> tuple[int, int]:
    """``doc[key]`` (``schema_version``; the approval's ``format_version``) as ``(major, minor)``.

    Raises
    ------
    error
        When it is not two integers, or its major is newer than ``supported``'s.

    """
    version = doc.get(key)
    if not (
        isinstance(version, list)
        and len(version) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) for v in version)
    ):
        raise error(f"{where}: {key} must be [major, minor], got {version!r}")
    major, minor = version
    if major > supported[0]:
        raise error(
            f"{where} uses {what} schema {major}.{minor}, newer than this auscult reads "
            f"({supported[0]}.x); {advice}"
        )
    return major, minor

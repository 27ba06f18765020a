"""The signing-key options of ``auscult approve`` and ``auscult review``, and the key they name.

Both commands sign a clinician's decision, so ``--key``, ``--demo-key`` and ``--new-key`` must
read and behave the same in each: one declaration here, one :func:`signing_key`.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from formats.console import err_console

if TYPE_CHECKING:
    from replay.keys import SigningKey

KeyOption = Annotated[
    Path | None,
    typer.Option("--key", help="Private signing key (default ~/.config/auscult/keys/)."),
]
DemoKeyOption = Annotated[
    bool, typer.Option("--demo-key", help="Sign with the demo key (virtual rig only).")
]
NewKeyOption = Annotated[
    bool, typer.Option("--new-key", help="Create the signing key (and trust it here).")
]


def signing_key(key: Path | None, *, demo_key: bool, new_key: bool, session: Path) -> SigningKey:
    """The key named by the options: the demo key, ``key`` (default path), or a new one there.

    A new key is trusted on this computer at once; the message says where its public half must
    go for the rig to accept what it signs. ``session`` is where the key must not live.
    """
    from replay.keys import (
        default_key_path,
        default_trusted_dir,
        demo_signing_key,
        generate_signing_key,
        load_signing_key,
        trust,
    )

    if demo_key:
        return demo_signing_key()
    path = key or default_key_path()
    if not new_key:
        return load_signing_key(path, session_dir=session)
    signing = generate_signing_key(path, session_dir=session)
    trusted = trust(signing.public_key)
    err_console.print(
        f"created signing key {path} (id {signing.key_id}); trusted here as {trusted}. "
        f"Copy {path.with_suffix('.pub')} into the rig's {default_trusted_dir()}"
    )
    return signing

"""``--max-image-pixels``: the one option every command that decodes recorded images takes.

Parsing the option sets the process-wide limit (:func:`app.recording.decoders.images.set_max_image_pixels`),
so the decoders, the dashboard's threads included, read it without it being passed down. Without the option
the limit is ``$HANDOVER_STUDIO_MAX_IMAGE_PIXELS``, else 40 MP.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any


def _pixels(text: str) -> int:
    from app.recording.decoders.images import parse_pixel_count

    try:
        return parse_pixel_count(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


class _SetLimit(argparse.Action):
    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: str | Sequence[Any] | None,
        option_string: str | None = None,
    ) -> None:
        from app.recording.decoders.images import set_max_image_pixels

        set_max_image_pixels(int(values))  # type: ignore[arg-type]
        setattr(namespace, self.dest, values)


def add_max_image_pixels(parser: argparse.ArgumentParser) -> None:
    """Add ``--max-image-pixels N`` to ``parser``."""
    parser.add_argument(
        "--max-image-pixels",
        type=_pixels,
        action=_SetLimit,
        default=None,
        metavar="N",
        help="refuse, without decoding, any recorded image whose header declares more than N pixels "
        "(e.g. 40e6 or 40M; default $HANDOVER_STUDIO_MAX_IMAGE_PIXELS, else 40M)",
    )

"""The three kinds of handle model (parser, auto-encoder, VAE), torch-free.

Apart from :mod:`shapehandles.models` so that configs and ``train --help`` name them without
importing torch.
"""

from __future__ import annotations

from typing import Literal

Kind = Literal["parser", "autoencoder", "vae"]
KINDS: tuple[str, ...] = ("parser", "autoencoder", "vae")

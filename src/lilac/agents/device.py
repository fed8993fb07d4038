"""Where an agent's tensors live: on the device its run computes on (``torch.get_default_device()``, which
the training loop sets for ``--device``), while its random generators stay on the CPU, so that their states
are the same whichever device a checkpoint is written or resumed on."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch


def random_draw(sample: Callable[..., torch.Tensor], *args: Any, generator: torch.Generator,
                **kwargs: Any) -> torch.Tensor:
    """``sample(*args, generator=generator)`` drawn on the generator's device, then moved to the default
    device (a no-op on the CPU)."""
    return sample(*args, generator=generator, device=generator.device,
                  **kwargs).to(torch.get_default_device())

"""Policy weights on the wire: a model's state dict as raw tensors in `Weights`, and back (never pickled)."""

from __future__ import annotations

import json

import numpy as np
import torch

from common.errors import WireError
from common.policy.config import PolicyConfig
from common.policy.network import InstructioNet
from common.wire.messages import Weights

WEIGHTS_MAX_BYTES = 1 << 30
"""The size limit of an encoded Weights message, sent or received: the paper model is about 253 MB."""


MAX_BLOCKS = 64
"""The most ViT blocks a received config may ask for (the paper's model has 12). Blocks are modules that
`to_model` builds, without tensors, before it compares the config with the tensors sent."""


MAX_VERSION_AHEAD = 1000
"""How far a weights version may lead the one a receiver holds. A learner publishes the next version
each time (a restarted one too), so a bigger jump is a forgery (the unauthenticated bus); refusing it
keeps an actor or the evaluator from following a version 1e9 and ignoring every real one after."""


def check_version(held: int | None, offered: int) -> None:
    """Raise WireError ("version_ahead") for weights more than MAX_VERSION_AHEAD above `held` (None: any)."""
    if held is not None and offered > held + MAX_VERSION_AHEAD:
        raise WireError(
            "version_ahead",
            f"policy version {offered} is more than {MAX_VERSION_AHEAD} ahead of the held {held}",
        )


def to_weights(model: InstructioNet, learner_run_id: str, policy_version: int) -> Weights:
    """The model's parameters and buffers as CPU arrays; bfloat16 travels as float32 (numpy has none)."""
    tensors = {}
    for name, tensor in model.state_dict().items():
        found = tensor.detach().to("cpu")
        if found.dtype == torch.bfloat16:
            found = found.float()
        tensors[name] = found.numpy().copy()
    return Weights(learner_run_id, policy_version, json.dumps(model.config.as_dict()), tensors)


def policy_config(weights: Weights) -> PolicyConfig:
    """The PolicyConfig the weights were trained with.

    Raises:
        WireError: ("bad_field") the config is not a PolicyConfig as JSON.
    """
    try:
        return PolicyConfig(**json.loads(weights.config))
    except (TypeError, ValueError) as exc:
        raise WireError("bad_field", f"Weights.config is not a policy config: {exc}") from None


def _check_fit(own: dict[str, torch.Tensor], weights: Weights) -> None:
    """Raise WireError ("bad_field") unless the weights hold exactly the tensors `own` names, shaped alike."""
    missing, extra = sorted(set(own) - set(weights.tensors)), sorted(set(weights.tensors) - set(own))
    if missing or extra:
        raise WireError(
            "bad_field", f"weights do not fit the model: missing {missing[:3]}, extra {extra[:3]}"
        )
    for name, target in own.items():
        array = np.asarray(weights.tensors[name])
        if tuple(array.shape) != tuple(target.shape):
            raise WireError(
                "bad_field", f"weights {name!r} have shape {array.shape}, the model {tuple(target.shape)}"
            )


def load_into(model: InstructioNet, weights: Weights) -> None:
    """Copy the tensors into `model` (same architecture), in place, on the model's device and dtypes.

    Raises:
        WireError: ("bad_field") names or shapes that do not fit the model, or another architecture.
    """
    if policy_config(weights) != model.config:
        raise WireError("bad_field", "these weights are of another policy config than the model's")
    own = model.state_dict()
    _check_fit(own, weights)
    _copy(own, weights)


def _copy(own: dict[str, torch.Tensor], weights: Weights) -> None:
    """Copy each tensor of `weights` into its namesake in `own` (checked to fit by `_check_fit`)."""
    with torch.no_grad():
        for name, target in own.items():  # torch.tensor copies: decoded arrays are read-only
            target.copy_(torch.tensor(np.asarray(weights.tensors[name])))


def to_model(weights: Weights, device: torch.device | str = "cpu") -> InstructioNet:
    """A new model built from the weights' config and loaded with them, in eval mode.

    The config is checked against the tensors sent before any memory is allocated for it, so a config
    that asks for a model bigger than its message (width 2**20 with a few tensors) costs nothing.

    Raises:
        WireError: ("bad_field") a config that is not a PolicyConfig, has more than MAX_BLOCKS blocks,
            or does not fit the tensors sent.
    """
    config = policy_config(weights)
    if config.blocks > MAX_BLOCKS:
        raise WireError("bad_field", f"Weights.config asks for {config.blocks} blocks, at most {MAX_BLOCKS}")
    with torch.device("meta"):  # shapes without storage
        _check_fit(InstructioNet(config).state_dict(), weights)
    model = InstructioNet(config).to(device)
    _copy(model.state_dict(), weights)  # fitted above: the same config builds the same names and shapes
    model.eval()
    return model

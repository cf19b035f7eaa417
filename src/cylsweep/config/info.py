"""The file of `cylsweep info`: dimensional θ and, optionally, a dimensional test input."""

from __future__ import annotations

from pathlib import Path

from pydantic import (
    ConfigDict,
)

from cylsweep.config.blocks import InputBlock, ThetaBlock
from cylsweep.config.loading import Block, parse, read_yaml


class InfoConfig(Block):
    """A file for `cylsweep info`: dimensional θ and, optionally, a dimensional test input.

    Other top-level blocks (those of a sweep job or an experiment) are allowed and ignored here,
    so one file can serve several commands.
    """

    model_config = ConfigDict(extra="allow", frozen=True)

    theta: ThetaBlock
    input: InputBlock | None = None


# pydantic puts the branch of a union in the key path: a kind of input, or a type such as
# `literal['paper', 'balanced']` or `tuple[float, float, float, float]`.


def load_info_config(path: str | Path) -> InfoConfig:
    return parse(InfoConfig, read_yaml(path), path)

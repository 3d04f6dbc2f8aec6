"""Comparing trained weights: the tensors of a checkpoint's nested ``model`` dict by name."""
import torch


def flat_tensors(tree, prefix=""):
    """{dotted key: tensor} of a nested dict of tensors."""
    out = {}
    for k, v in tree.items():
        if isinstance(v, dict):
            out.update(flat_tensors(v, f"{prefix}{k}."))
        elif isinstance(v, torch.Tensor):
            out[prefix + k] = v
    return out

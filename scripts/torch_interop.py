#!/usr/bin/env python3
"""PyTorch interop check of a gridnav run folder: checkpoint.safetensors loads into the matching
torch model with `safetensors.torch.load_file` + `load_state_dict(strict=True)`, and that model's
Q-values on the observation windows of an eval trace equal the ones gridnav computed.

Usage: python scripts/torch_interop.py RUN_DIR TRACE.jsonl
  (TRACE from `gridnav eval --run RUN_DIR --trace TRACE.jsonl`; the venv needs torch and
  safetensors: `pip install torch safetensors`). Exits 1 when a Q-value differs by more than 1e-4
  relative to the largest |Q| of its step.
"""
import json
import sys

import torch
import torch.nn as nn
from safetensors import safe_open
from safetensors.torch import load_file


class Gru(nn.Module):
    """model `gru`: nn.GRU(11, H, L) over the window, the last step -> fc1 (64) -> ReLU -> fc2 (8)."""

    def __init__(self, layers, hidden):
        super().__init__()
        self.gru = nn.GRU(11, hidden, layers, batch_first=True)
        self.fc1, self.fc2 = nn.Linear(hidden, 64), nn.Linear(64, 8)

    def forward(self, x):
        out, _ = self.gru(x)
        return self.fc2(torch.relu(self.fc1(out[:, -1])))


class Mlp(nn.Module):
    """model `mlp` (DDQN): the newest observation -> fc1 (64) -> ReLU -> fc2 (64) -> ReLU -> fc3 (8)."""

    def __init__(self):
        super().__init__()
        self.fc1, self.fc2, self.fc3 = nn.Linear(11, 64), nn.Linear(64, 64), nn.Linear(64, 8)

    def forward(self, x):
        return self.fc3(torch.relu(self.fc2(torch.relu(self.fc1(x[:, -1])))))


def main(run, trace):
    path = f"{run}/checkpoint.safetensors"
    with safe_open(path, framework="pt") as f:
        meta = f.metadata()
    state = load_file(path)
    if meta["model"] == "gru":
        layers = sum(1 for k in state if k.startswith("gru.weight_ih_l"))
        model = Gru(layers, state["gru.weight_hh_l0"].shape[1])
    else:
        model = Mlp()
    model.load_state_dict(state, strict=True)
    steps = [json.loads(line) for line in open(trace)]
    x = torch.tensor([s["window"] for s in steps], dtype=torch.float32)
    with torch.no_grad():
        q = model(x)
    worst = 0.0
    for s, row in zip(steps, q.tolist()):
        scale = max(max(abs(v) for v in s["q"]), 1e-6)
        worst = max(worst, max(abs(a - b) for a, b in zip(row, s["q"])) / scale)
    print(f"torch {torch.__version__}: {meta['model']} net from {path}, {len(steps)} trace steps, "
          f"worst relative Q difference {worst:.2e}")
    return 0 if worst <= 1e-4 else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))

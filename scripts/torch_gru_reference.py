#!/usr/bin/env python3
"""Reference Q-values of the `gru` model from torch.nn.GRU, pinned in tests/nn_torch_pinned.rs.

Network: nn.GRU(D=3, H=5, L=3, batch_first) -> last step -> Linear(5, 64) -> ReLU -> Linear(64, 8).
Parameters, in state_dict order flattened row-major, are w[i] = 0.5 * sin(0.37 * i + 0.1);
inputs x[b, t, d] (flat index k) = cos(0.91 * k + 0.3), B = 2, T = 4. Runs in float64.
Set-up: python3 -m venv v && v/bin/pip install torch numpy; v/bin/python scripts/torch_gru_reference.py
"""
import math
import torch
import torch.nn as nn

D, H, L, T, B = 3, 5, 3, 4, 2
torch.set_default_dtype(torch.float64)
gru = nn.GRU(D, H, L, batch_first=True)
fc1, fc2 = nn.Linear(H, 64), nn.Linear(64, 8)
params = [p for _, p in gru.named_parameters()] + [fc1.weight, fc1.bias, fc2.weight, fc2.bias]
names = [n for n, _ in gru.named_parameters()] + ["fc1.weight", "fc1.bias", "fc2.weight", "fc2.bias"]
i = 0
with torch.no_grad():
    for p in params:
        flat = torch.tensor([0.5 * math.sin(0.37 * (i + k) + 0.1) for k in range(p.numel())])
        p.copy_(flat.view_as(p))
        i += p.numel()
    x = torch.tensor([math.cos(0.91 * k + 0.3) for k in range(B * T * D)]).view(B, T, D)
    out, hn = gru(x)
    q = fc2(torch.relu(fc1(out[:, -1])))
print("# torch", torch.__version__, "params", i, "order", names)
print("// last hidden state of the top layer [B, H]")
print("const H_LAST: [f64; %d] = [%s];" % (B * H, ", ".join("%.17e" % v for v in out[:, -1].flatten().tolist())))
print("// Q-values [B, 8]")
print("const Q: [f64; %d] = [%s];" % (B * 8, ", ".join("%.17e" % v for v in q.flatten().tolist())))

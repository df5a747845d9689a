"""Float64 second-order golden values from PyTorch for autograd's
graph-building rules (autograd/tests/golden_second_order.rs reads them).

For each case: random inputs x_i and output cotangent v; the first-order
gradients g_i = ∂⟨v, f(x)⟩/∂x_i built with create_graph=True; random
directions u_i; and the second-order values, the gradient of
s = Σ_i ⟨u_i, g_i⟩ with respect to every x_i and to v. Written as JSON
(values as Python reprs of float64, exact), one file per case, into
autograd/tests/golden/.

    python3 scripts/golden_second_order.py
"""

import json
import os

import torch
import torch.nn.functional as F

torch.manual_seed(0)
OUT = os.path.join(os.path.dirname(__file__), "..", "autograd", "tests", "golden")


def warp(img, disp, sign):
    """SPEC §3's horizontal warp as the workspace defines it: sample at
    p = x + sign·disp, linearly along x; a position outside (0, W − 1) is
    clamped to the edge and passes no gradient to the disparity."""
    n, c, h, w = img.shape
    xs = torch.arange(w, dtype=img.dtype).view(1, 1, 1, w)
    p = xs + sign * disp
    inside = (p > 0) & (p < w - 1)
    edge = torch.where(p >= w - 1, torch.full_like(p, w - 1.0), torch.zeros_like(p))
    pc = torch.where(inside, p, edge)
    x0 = torch.floor(pc).clamp(max=w - 1).long()
    x1 = torch.where(inside, x0 + 1, x0)
    f = torch.where(inside, pc - x0.to(img.dtype), torch.zeros_like(pc))
    i0 = x0.expand(n, c, h, w)
    i1 = x1.expand(n, c, h, w)
    return (1 - f) * img.gather(3, i0) + f * img.gather(3, i1)


def case(name, f, inputs, **params):
    xs = [t.clone().requires_grad_(True) for t in inputs.values()]
    y = f(*xs)
    v = torch.randn_like(y).requires_grad_(True)
    gs = torch.autograd.grad(y, xs, v, create_graph=True)
    us = [torch.randn_like(g) for g in gs]
    s = sum((u * g).sum() for u, g in zip(us, gs))
    second = torch.autograd.grad(s, xs + [v], allow_unused=True)
    second = [torch.zeros_like(t) if h is None else h for t, h in zip(xs + [v], second)]

    def t(x):
        return {"shape": list(x.shape), "values": [float(a) for a in x.detach().flatten()]}

    names = list(inputs)
    doc = {
        "case": name,
        "params": params,
        "inputs": {k: t(x) for k, x in zip(names, xs)},
        "grad_output": t(v),
        "first": {k: t(g) for k, g in zip(names, gs)},
        "directions": {k: t(u) for k, u in zip(names, us)},
        "second": {k: t(h) for k, h in zip(names + ["grad_output"], second)},
    }
    with open(os.path.join(OUT, f"{name}.json"), "w") as fh:
        json.dump(doc, fh)
    print(name, {k: list(x.shape) for k, x in inputs.items()})


d = torch.float64
case(
    "conv2d",
    lambda x, w, b: F.conv2d(x, w, b, stride=(2, 1), padding=(1, 1), dilation=(1, 2)).square(),
    {"x": torch.randn(1, 2, 5, 6, dtype=d), "w": torch.randn(3, 2, 3, 2, dtype=d), "b": torch.randn(3, dtype=d)},
    stride=[2, 1], padding=[1, 1], dilation=[1, 2],
)
case(
    "batch_norm_train",
    lambda x, w, b: F.batch_norm(x, None, None, w, b, training=True, eps=1e-5).square(),
    {"x": torch.randn(2, 3, 3, 2, dtype=d), "w": torch.rand(3, dtype=d) + 0.5, "b": torch.randn(3, dtype=d)},
    eps=1e-5,
)
rm, rv = torch.randn(3, dtype=d), torch.rand(3, dtype=d) + 0.5
case(
    "batch_norm_eval",
    lambda x, w, b: F.batch_norm(x, rm, rv, w, b, training=False, eps=1e-5).square(),
    {"x": torch.randn(2, 3, 3, 2, dtype=d), "w": torch.rand(3, dtype=d) + 0.5, "b": torch.randn(3, dtype=d)},
    eps=1e-5, running_mean=[float(a) for a in rm], running_var=[float(a) for a in rv],
)
# Disparities of a few pixels, some samples off both ends, none within
# 0.05 of a whole pixel (where the bilinear weights switch).
disp = torch.rand(1, 1, 3, 7, dtype=d) * 5 - 2.5
disp = torch.floor(disp) + (disp - torch.floor(disp)).clamp(0.05, 0.95)
case(
    "warp",
    lambda img, disp: warp(img, disp, -1.0).square(),
    {"img": torch.randn(1, 2, 3, 7, dtype=d), "disp": disp},
    sign=-1.0,
)

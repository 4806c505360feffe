#!/usr/bin/env python3
"""The reference NCSNv2 in PyTorch, for `tests/model_vs_pytorch.rs`.

A compact, self-contained re-implementation of ermongroup/ncsnv2 (MIT licence, Yang Song):
`models/ncsnv2.py` (class NCSNv2, the branch for images other than 28 x 28), the classes of
`models/layers.py` it uses (ResidualBlock, ConvMeanPool, RCUBlock, MSFBlock, CRPBlock,
RefineBlock) and `InstanceNorm2dPlus` of `models/normalization.py`, with the configuration the
project uses (one channel, ELU, InstanceNorm++, no logit transform, not rescaled). Module and
parameter names are those of the original, so its `state_dict` keys are the originals', minus
the `sigmas` buffer: here the forward pass takes each sample's sigma instead of a label.

Usage:
    pytorch_reference.py WEIGHTS.safetensors INPUTS.safetensors OUT.safetensors
        Builds the network from the weights (ngf from `begin_conv.weight`), loads them with
        strict=True, runs forward on INPUTS' `x` [B, 1, 6, n] and `sigma` [B] and writes `out`.
    pytorch_reference.py --bench NGF NODES
        Times forward (batch 1 / 32 / 100) and a DSM training step with Adam (batch 128) on
        the CPU with torch.set_num_threads(2) and prints one JSON line.
    pytorch_reference.py --bench-sample NGF NODES BATCH
        Times one batch of annealed Langevin sampling with the paper's schedule (1,301
        evaluations) on two threads and prints one JSON line.

Only torch and the standard library are needed (safetensors files are read and written here).
"""

import json
import struct
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F


# ----- safetensors, float32 only -----

def read_safetensors(path):
    with open(path, "rb") as f:
        data = f.read()
    (header_len,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8:8 + header_len])
    base = 8 + header_len
    tensors = {}
    for name, info in header.items():
        if name == "__metadata__":
            continue
        if info["dtype"] != "F32":
            raise ValueError(f"{name}: dtype {info['dtype']}, expected F32")
        start, end = info["data_offsets"]
        buf = bytearray(data[base + start:base + end])
        t = torch.frombuffer(buf, dtype=torch.float32) if buf else torch.zeros(0)
        tensors[name] = t.reshape(info["shape"]).clone()
    return tensors


def write_safetensors(path, tensors):
    header, chunks, offset = {}, [], 0
    for name, t in tensors.items():
        t = t.detach().to(torch.float32).contiguous().cpu()
        raw = t.view(torch.uint8).flatten()
        blob = bytes(raw.tolist())
        header[name] = {"dtype": "F32", "shape": list(t.shape),
                        "data_offsets": [offset, offset + len(blob)]}
        chunks.append(blob)
        offset += len(blob)
    text = json.dumps(header).encode()
    text += b" " * ((8 - len(text) % 8) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(text)))
        f.write(text)
        for blob in chunks:
            f.write(blob)


# ----- the network (names as in ermongroup/ncsnv2) -----

def conv1x1(cin, cout, bias=True):
    return nn.Conv2d(cin, cout, kernel_size=1, stride=1, padding=0, bias=bias)


def conv3x3(cin, cout, bias=True):
    return nn.Conv2d(cin, cout, kernel_size=3, stride=1, padding=1, bias=bias)


def dilated_conv3x3(cin, cout, dilation, bias=True):
    return nn.Conv2d(cin, cout, kernel_size=3, padding=dilation, dilation=dilation, bias=bias)


class InstanceNorm2dPlus(nn.Module):
    def __init__(self, num_features):
        super().__init__()
        self.num_features = num_features
        self.instance_norm = nn.InstanceNorm2d(num_features, affine=False,
                                               track_running_stats=False)
        self.alpha = nn.Parameter(torch.zeros(num_features))
        self.gamma = nn.Parameter(torch.zeros(num_features))
        self.alpha.data.normal_(1, 0.02)
        self.gamma.data.normal_(1, 0.02)
        self.beta = nn.Parameter(torch.zeros(num_features))

    def forward(self, x):
        means = torch.mean(x, dim=(2, 3))
        m = torch.mean(means, dim=-1, keepdim=True)
        v = torch.var(means, dim=-1, keepdim=True)
        means = (means - m) / (torch.sqrt(v + 1e-5))
        h = self.instance_norm(x)
        h = h + means[..., None, None] * self.alpha[..., None, None]
        return (self.gamma.view(-1, self.num_features, 1, 1) * h
                + self.beta.view(-1, self.num_features, 1, 1))


class ConvMeanPool(nn.Module):
    def __init__(self, cin, cout, kernel_size=3):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, kernel_size, stride=1, padding=kernel_size // 2)

    def forward(self, x):
        out = self.conv(x)
        return sum([out[:, :, ::2, ::2], out[:, :, 1::2, ::2],
                    out[:, :, ::2, 1::2], out[:, :, 1::2, 1::2]]) / 4.


class ResidualBlock(nn.Module):
    def __init__(self, cin, cout, resample=None, dilation=None):
        super().__init__()
        self.act = nn.ELU()
        self.input_dim, self.output_dim, self.resample = cin, cout, resample
        if resample == "down":
            if dilation is not None:
                self.conv1 = dilated_conv3x3(cin, cin, dilation)
                self.normalize2 = InstanceNorm2dPlus(cin)
                self.conv2 = dilated_conv3x3(cin, cout, dilation)
                shortcut = lambda a, b: dilated_conv3x3(a, b, dilation)
            else:
                self.conv1 = conv3x3(cin, cin)
                self.normalize2 = InstanceNorm2dPlus(cin)
                self.conv2 = ConvMeanPool(cin, cout, 3)
                shortcut = lambda a, b: ConvMeanPool(a, b, 1)
        elif resample is None:
            if dilation is not None:
                shortcut = lambda a, b: dilated_conv3x3(a, b, dilation)
                self.conv1 = dilated_conv3x3(cin, cout, dilation)
                self.normalize2 = InstanceNorm2dPlus(cout)
                self.conv2 = dilated_conv3x3(cout, cout, dilation)
            else:
                shortcut = conv1x1
                self.conv1 = conv3x3(cin, cout)
                self.normalize2 = InstanceNorm2dPlus(cout)
                self.conv2 = conv3x3(cout, cout)
        else:
            raise ValueError(resample)
        if cout != cin or resample is not None:
            self.shortcut = shortcut(cin, cout)
        self.normalize1 = InstanceNorm2dPlus(cin)

    def forward(self, x):
        out = self.conv1(self.act(self.normalize1(x)))
        out = self.conv2(self.act(self.normalize2(out)))
        if self.output_dim == self.input_dim and self.resample is None:
            return x + out
        return self.shortcut(x) + out


class RCUBlock(nn.Module):
    def __init__(self, features, n_blocks, n_stages):
        super().__init__()
        for i in range(n_blocks):
            for j in range(n_stages):
                setattr(self, f"{i + 1}_{j + 1}_conv", conv3x3(features, features, bias=False))
        self.n_blocks, self.n_stages, self.act = n_blocks, n_stages, nn.ELU()

    def forward(self, x):
        for i in range(self.n_blocks):
            residual = x
            for j in range(self.n_stages):
                x = getattr(self, f"{i + 1}_{j + 1}_conv")(self.act(x))
            x += residual
        return x


class MSFBlock(nn.Module):
    def __init__(self, in_planes, features):
        super().__init__()
        self.convs = nn.ModuleList([conv3x3(c, features, bias=True) for c in in_planes])
        self.features = features

    def forward(self, xs, shape):
        sums = torch.zeros(xs[0].shape[0], self.features, *shape, device=xs[0].device)
        for conv, x in zip(self.convs, xs):
            sums += F.interpolate(conv(x), size=shape, mode="bilinear", align_corners=True)
        return sums


class CRPBlock(nn.Module):
    def __init__(self, features, n_stages):
        super().__init__()
        self.convs = nn.ModuleList([conv3x3(features, features, bias=False)
                                    for _ in range(n_stages)])
        self.maxpool = nn.MaxPool2d(kernel_size=5, stride=1, padding=2)
        self.act = nn.ELU()

    def forward(self, x):
        x = self.act(x)
        path = x
        for conv in self.convs:
            path = conv(self.maxpool(path))
            x = path + x
        return x


class RefineBlock(nn.Module):
    def __init__(self, in_planes, features, start=False, end=False):
        super().__init__()
        self.n_blocks = len(in_planes)
        self.adapt_convs = nn.ModuleList([RCUBlock(c, 2, 2) for c in in_planes])
        self.output_convs = RCUBlock(features, 3 if end else 1, 2)
        if not start:
            self.msf = MSFBlock(in_planes, features)
        self.crp = CRPBlock(features, 2)

    def forward(self, xs, output_shape):
        hs = [rcu(x) for rcu, x in zip(self.adapt_convs, xs)]
        h = self.msf(hs, output_shape) if self.n_blocks > 1 else hs[0]
        return self.output_convs(self.crp(h))


class NCSNv2(nn.Module):
    def __init__(self, ngf, channels=1):
        super().__init__()
        f = ngf
        self.act = nn.ELU()
        self.begin_conv = nn.Conv2d(channels, f, 3, stride=1, padding=1)
        self.normalizer = InstanceNorm2dPlus(f)
        self.end_conv = nn.Conv2d(f, channels, 3, stride=1, padding=1)
        self.res1 = nn.ModuleList([ResidualBlock(f, f), ResidualBlock(f, f)])
        self.res2 = nn.ModuleList([ResidualBlock(f, 2 * f, "down"),
                                   ResidualBlock(2 * f, 2 * f)])
        self.res3 = nn.ModuleList([ResidualBlock(2 * f, 2 * f, "down", dilation=2),
                                   ResidualBlock(2 * f, 2 * f, dilation=2)])
        self.res4 = nn.ModuleList([ResidualBlock(2 * f, 2 * f, "down", dilation=4),
                                   ResidualBlock(2 * f, 2 * f, dilation=4)])
        self.refine1 = RefineBlock([2 * f], 2 * f, start=True)
        self.refine2 = RefineBlock([2 * f, 2 * f], 2 * f)
        self.refine3 = RefineBlock([2 * f, 2 * f], f)
        self.refine4 = RefineBlock([f, f], f, end=True)

    def forward(self, x, sigma):
        h = 2 * x - 1.
        out = self.begin_conv(h)
        layer1 = out
        for m in self.res1:
            layer1 = m(layer1)
        layer2 = layer1
        for m in self.res2:
            layer2 = m(layer2)
        layer3 = layer2
        for m in self.res3:
            layer3 = m(layer3)
        layer4 = layer3
        for m in self.res4:
            layer4 = m(layer4)
        ref1 = self.refine1([layer4], layer4.shape[2:])
        ref2 = self.refine2([layer3, ref1], layer3.shape[2:])
        ref3 = self.refine3([layer2, ref2], layer2.shape[2:])
        out = self.refine4([layer1, ref3], layer1.shape[2:])
        out = self.end_conv(self.act(self.normalizer(out)))
        return out / sigma.view(x.shape[0], *([1] * len(x.shape[1:])))


# ----- commands -----

def forward_command(weights_path, inputs_path, out_path):
    weights = read_safetensors(weights_path)
    inputs = read_safetensors(inputs_path)
    ngf = weights["begin_conv.weight"].shape[0]
    net = NCSNv2(ngf)
    net.load_state_dict(weights, strict=True)
    with torch.no_grad():
        out = net(inputs["x"], inputs["sigma"])
    write_safetensors(out_path, {"out": out})


def bench_command(ngf, nodes):
    torch.set_num_threads(2)
    torch.manual_seed(0)
    net = NCSNv2(ngf)

    def timed(fn, reps):
        """The fastest of five rounds of `reps` calls, after one warm-up call."""
        fn()
        best = float("inf")
        for _ in range(5):
            start = time.perf_counter()
            for _ in range(reps):
                fn()
            best = min(best, (time.perf_counter() - start) / reps)
        return best

    result = {"torch": torch.__version__, "threads": torch.get_num_threads(), "ngf": ngf,
              "nodes": nodes, "params": sum(p.numel() for p in net.parameters())}
    with torch.no_grad():
        for batch, reps in [(1, 50), (32, 8), (100, 3)]:
            x = torch.rand(batch, 1, 6, nodes)
            sigma = torch.full((batch,), 0.5)
            result[f"forward_ms_b{batch}"] = 1e3 * timed(lambda: net(x, sigma), reps)

    sigmas = torch.exp(torch.linspace(torch.log(torch.tensor(10.)), torch.log(torch.tensor(0.01)),
                                      260))
    opt = torch.optim.Adam(net.parameters(), lr=1e-4, betas=(0.9, 0.999), eps=1e-8)
    data = torch.rand(128, 1, 6, nodes)

    def step():
        labels = torch.randint(0, len(sigmas), (data.shape[0],))
        used = sigmas[labels].view(-1, 1, 1, 1)
        noise = torch.randn_like(data) * used
        target = -noise / used ** 2
        scores = net(data + noise, sigmas[labels])
        loss = (0.5 * ((scores - target) ** 2).sum(dim=(1, 2, 3)) * used.flatten() ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    result["train_step_s_b128"] = timed(step, 3)

    labels = torch.randint(0, len(sigmas), (data.shape[0],))
    xin = data + torch.randn_like(data) * sigmas[labels].view(-1, 1, 1, 1)

    def forward_backward():
        loss = net(xin, sigmas[labels]).square().mean()
        opt.zero_grad()
        loss.backward()

    result["forward_grad_s_b128"] = timed(lambda: net(xin, sigmas[labels]), 3)
    result["forward_backward_s_b128"] = timed(forward_backward, 3)
    print(json.dumps(result))


def bench_sample_command(ngf, nodes, batch):
    """Annealed Langevin as ncsnv2's `anneal_Langevin_dynamics` with the paper's 64-node
    schedule (sigma 10 -> 0.01, L 260, T 5, eps 1.00098684e-5, final denoising step: 1,301
    evaluations), one batch, two threads, untrained weights (the time does not depend on them)."""
    torch.set_num_threads(2)
    torch.manual_seed(0)
    net = NCSNv2(ngf)
    sigmas = torch.exp(torch.linspace(torch.log(torch.tensor(10.)), torch.log(torch.tensor(0.01)), 260))
    eps, steps = 1.00098684e-5, 5
    start = time.perf_counter()
    with torch.no_grad():
        x = torch.rand(batch, 1, 6, nodes)
        for sigma in sigmas:
            labels = torch.full((batch,), float(sigma))
            step_size = eps * (sigma / sigmas[-1]) ** 2
            for _ in range(steps):
                noise = torch.randn_like(x)
                x = x + step_size * net(x, labels) + noise * torch.sqrt(step_size * 2)
        x = x + sigmas[-1] ** 2 * net(x, torch.full((batch,), float(sigmas[-1])))
        x.clamp_(0.0, 1.0)
    seconds = time.perf_counter() - start
    print(json.dumps({"torch": torch.__version__, "threads": torch.get_num_threads(), "batch": batch,
                      "evaluations": 260 * steps + 1, "seconds": seconds,
                      "seconds_per_trajectory": seconds / batch}))


def main(argv):
    if len(argv) == 4 and argv[1] == "--bench":
        bench_command(int(argv[2]), int(argv[3]))
    elif len(argv) == 5 and argv[1] == "--bench-sample":
        bench_sample_command(int(argv[2]), int(argv[3]), int(argv[4]))
    elif len(argv) == 4:
        forward_command(argv[1], argv[2], argv[3])
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main(sys.argv)

"""Hand-written forward and backward of the ensemble sensorimotor network (no autograd).

Why: the step is compute-bound on small batched matrices, and autograd's per-op overhead,
allocations and separate bias / SELU passes (each a trip over arrays larger than L2) cost
as much as the matrix products.  Here every layer is one ``bmm`` into a preallocated
buffer followed by one fused pass (bias + activation forward; activation derivative +
bias gradient backward), thin layers (a few inputs) are broadcast multiply-adds inside the
fused pass, and all gradients land in preallocated tensors that the Trainer hands to
fused Adam.

Two kernels back the fused passes: :mod:`sm_learner.cpu_kernels` (compiled C, CPU float32)
or, when those are unavailable or the tensors live on a GPU, ATen ops that perform exactly
autograd's arithmetic (``baddbmm``, ``selu``/``relu`` and their ``elu_backward`` /
``threshold_backward``), so that path reproduces the autograd reference bit for bit.

The arithmetic is the model's (``SensorimotorNet.forward``): Net_enc on m_t and m_t1 in one
pass (2B rows), Net_pred on [h_t, h_t1, s_t]; loss per member = mean over the batch of the
squared prediction error summed over sensation components.
"""
from __future__ import annotations

import torch

from . import cpu_kernels

THIN = 4  # layers with at most this many inputs run as broadcast multiply-adds (C kernels only)
# Layers with fewer outputs than this (the encoding, a scan's prediction) have their products
# computed transposed (y^T = W^T x^T, dW^T = g^T x) into a scratch buffer and copied back: MKL's
# batched sgemm took 150-190 us for (10 x 100 x 100) @ (100 x 10) and 45-100 us so (C kernels only)
NARROW = 16


class FusedStep:
    """Loss and gradients for all members in one pass; buffers sized for (K, B) at first use."""

    def __init__(self, model, use_kernels: bool = True):
        self.model = model
        self.act = model.activation
        self.lib = cpu_kernels.load() if use_kernels else None
        # the C kernels read raw memory: contiguous float32 CPU parameters only
        if self.lib is not None and not all(p.device.type == "cpu" and p.dtype == torch.float32
                                            and p.is_contiguous() for p in model.parameters()):
            self.lib = None
        self.layers = [(m.weights[i], m.biases[i]) for m in (model.enc, model.pred) for i in range(len(m.weights))]
        self.n_enc = len(model.enc.weights)
        self.gw = [torch.zeros_like(w) for w, _ in self.layers]
        self.gb = [torch.zeros_like(b) for _, b in self.layers]
        by_id = {id(t): g for (w, b), gw, gb in zip(self.layers, self.gw, self.gb) for t, g in ((w, gw), (b, gb))}
        self.grads = [by_id[id(p)] for p in model.parameters()]  # model.parameters() order
        self._shape = None

    @property
    def path(self) -> str:
        return "fused C kernels" if self.lib is not None else "hand-written backward, ATen ops"

    def _alloc(self, K: int, B: int, dev) -> None:
        sizes_e, sizes_p = self.model.enc.sizes, self.model.pred.sizes
        e = lambda r, w: torch.empty(K, r, w, device=dev)  # noqa: E731
        self.x_enc = e(2 * B, sizes_e[0])
        self.x_pred = e(B, sizes_p[0])
        rows = [2 * B] * (len(sizes_e) - 1) + [B] * (len(sizes_p) - 1)
        widths = list(sizes_e[1:]) + list(sizes_p[1:])
        self.y = [e(r, w) for r, w in zip(rows, widths)]        # layer outputs (post-activation)
        self.z = [None] * len(rows)                             # pre-activation (ATen path only)
        self.g = [e(r, w) for r, w in zip(rows, widths)]        # gradient w.r.t. pre-activation
        self.gx_pred = e(B, sizes_p[0])
        # per narrow layer: W^T, y^T and dW^T scratch (the C-kernel path only)
        self.narrow = {}
        if self.lib is not None:
            for i, ((w, _), r) in enumerate(zip(self.layers, rows)):
                fan_in, out = w.shape[1], w.shape[2]
                if out < NARROW and fan_in > THIN:
                    self.narrow[i] = (e(out, fan_in), e(out, r), e(out, fan_in))
        self._shape = (K, B)

    @torch.no_grad()
    def loss_and_grads(self, m_t, s_t, m_t1, s_t1, weight: torch.Tensor | None) -> torch.Tensor:
        """Normalised inputs (K, B, d); ``weight`` (K,) multiplies each member's loss in the
        gradient (1 = update, 0 = frozen; None = all 1).  Returns the loss (K,) before the
        update; gradients in ``self.grads`` (model.parameters() order)."""
        K, B = m_t.shape[0], m_t.shape[1]
        if self._shape != (K, B):
            self._alloc(K, B, m_t.device)
        ne, dh = self.n_enc, self.model.dim_h
        self.x_enc[:, :B].copy_(m_t)
        self.x_enc[:, B:].copy_(m_t1)
        x = self.x_enc
        for i, (w, b) in enumerate(self.layers):
            last = i == ne - 1 or i == len(self.layers) - 1
            if i == ne:  # Net_pred input: [h_t, h_t1, s_t]
                h = self.y[ne - 1]
                self.x_pred[:, :, :dh].copy_(h[:, :B])
                self.x_pred[:, :, dh:2 * dh].copy_(h[:, B:])
                self.x_pred[:, :, 2 * dh:].copy_(s_t)
                x = self.x_pred
            self._forward_layer(i, x, w, b, None if last else self.act)
            x = self.y[i]
        diff = self.y[-1] - s_t1
        loss = diff.pow(2).sum(-1).mean(-1)
        # d loss_k / d pred, as autograd computes it for sum_k weight_k * loss_k
        scale = torch.full((K,), 1.0 / B, device=diff.device) if weight is None else weight / B
        g = self.g[-1]
        torch.mul(diff * 2, scale.view(K, 1, 1), out=g)
        n = len(self.layers)
        for i in range(n - 1, -1, -1):
            w, b = self.layers[i]
            gw, gb = self.gw[i], self.gb[i]
            g = self.g[i]
            if i == n - 1 or i == ne - 1:   # output layers: no activation
                if self.lib is not None:  # act None: only the bias gradient (y is not read)
                    cpu_kernels.act_grad_bias_(self.lib, g, g, gb, None)
                else:
                    torch.sum(g, 1, keepdim=True, out=gb)
            x = self.x_enc if i == 0 else (self.x_pred if i == ne else self.y[i - 1])
            if i in self.narrow:   # dW^T = g^T x, then transposed back
                gwt = self.narrow[i][2]
                torch.bmm(g.transpose(1, 2), x, out=gwt)
                gw.copy_(gwt.transpose(1, 2))
            else:
                torch.bmm(x.transpose(1, 2), g, out=gw)
            if i == 0:
                break
            if i == ne:  # back into Net_enc through [h_t, h_t1, s_t]
                torch.bmm(g, w.transpose(1, 2), out=self.gx_pred)
                gh = self.g[ne - 1]
                gh[:, :B].copy_(self.gx_pred[:, :, :dh])
                gh[:, B:].copy_(self.gx_pred[:, :, dh:2 * dh])
                continue
            gp = self.g[i - 1]
            torch.bmm(g, w.transpose(1, 2), out=gp)
            self._backward_act(i - 1, gp, self.gb[i - 1])
        return loss

    def _forward_layer(self, i: int, x, w, b, act) -> None:
        y = self.y[i]
        if self.lib is not None:
            if x.shape[2] <= THIN:
                cpu_kernels.thin_act(self.lib, x, w, b, y, act)
                return
            if i in self.narrow:   # y^T = W^T x^T, then transposed back
                wt, yt, _ = self.narrow[i]
                wt.copy_(w.transpose(1, 2))
                torch.bmm(wt, x.transpose(1, 2), out=yt)
                y.copy_(yt.transpose(1, 2))
            else:
                torch.bmm(x, w, out=y)
            cpu_kernels.bias_act_(self.lib, y, b, act)
            return
        z = torch.baddbmm(b, x, w)  # ATen path: autograd's own ops, freshly allocated
        self.z[i] = z
        self.y[i] = torch.selu(z) if act == "selu" else (torch.relu(z) if act == "relu" else z)

    def _backward_act(self, i: int, g, gb) -> None:
        """g (gradient w.r.t. layer i's output) -> gradient w.r.t. its pre-activation; bias grad."""
        if self.lib is not None:
            cpu_kernels.act_grad_bias_(self.lib, g, self.y[i], gb, self.act)
            return
        if self.act == "selu":  # what autograd runs for torch.selu (derivative from the input)
            g.copy_(torch.ops.aten.elu_backward(g, cpu_kernels.SELU_ALPHA, cpu_kernels.SELU_SCALE, 1.0,
                                                False, self.z[i]))
        else:  # torch.relu saves its result
            g.copy_(torch.ops.aten.threshold_backward(g, self.y[i], 0.0))
        torch.sum(g, 1, keepdim=True, out=gb)

"""Fused CPU kernels for the Trainer's hand-written step: bias + activation in one pass,
activation derivative + bias gradient in one pass, thin layers as broadcast multiply-adds.

Why: with ATen each of these is a separate pass over (K, rows, width) float32 arrays that
do not fit in L2, and ATen's SELU (elu) costs ~1.4 ns per element against ~0.3 for exp: in
the profile SELU forward + backward was a quarter of the step.  The kernels are plain C
compiled with the system C compiler on first use (``-O3 -march=native``, a fraction of a
second) into a per-user cache, and called through ctypes on the tensors' memory.  Without
a C compiler (or with ``SM_LEARNER_KERNELS=0``) :func:`load` returns None and the Trainer
uses ATen ops instead (same arithmetic as autograd, slower).

SELU's ``expm1`` is our own: a degree-9 Taylor series on [-0.5, 0], else ``exp - 1`` with
exp by range reduction (x = n ln2 + r, |r| <= ln2/2, degree-7 Taylor on r, 2^n through the
exponent bits).  Relative error is a few float32 ulps, i.e. float noise against ATen's.
The derivative uses the saved output: selu'(x) = y + scale*alpha for x <= 0.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import torch

SELU_ALPHA = 1.6732632423543772848170429916717
SELU_SCALE = 1.0507009873554804934193349852946
ACT_CODES = {None: 0, "selu": 1, "relu": 2}

_SOURCE = r"""
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#define SA 1.7580993408473766f   /* scale * alpha */
#define SC 1.0507009873554805f   /* scale */

static inline float expm1_neg(float x) {
    /* expm1 for x <= 0 (larger x is clamped to 0 by the caller's select); branch-free so the
       loops vectorise.  x = n ln2 + r; expm1(x) = 2^n expm1(r) + (2^n - 1), exact at n = 0. */
    float t = x < -87.0f ? -87.0f : (x > 0.0f ? 0.0f : x);
    float n = __builtin_rintf(t * 1.4426950408889634f);
    float r = t - n * 0.693145751953125f;
    r = r - n * 1.428606765330187e-06f;
    float q = r * (1.0f + r * (0.5f + r * (0.16666667f + r * (0.041666668f
              + r * (0.008333334f + r * (0.0013888889f + r * 0.0001984127f))))));
    int32_t bits = ((int32_t)n + 127) << 23;
    float two_n;
    memcpy(&two_n, &bits, 4);
    return two_n * q + (two_n - 1.0f);
}

/* y[k,r,o] = act(y[k,r,o] + b[k,o]) in place; y (K,R,O) contiguous, b (K,O).
   Per member: the bias by rows, then the activation over the member's whole block in one
   flat loop (row-wise loops leave a scalar tail per row, and a scalar expm1 is expensive);
   the block (<= 200 x 200 floats) is still in L2 for the second loop. */
void bias_act(float *restrict y, const float *restrict b, long K, long R, long O, int a) {
    for (long k = 0; k < K; k++) {
        const float *bk = b + k * O;
        float *yk = y + k * R * O;
        for (long r = 0; r < R; r++) {
            float *row = yk + r * O;
            #pragma omp simd
            for (long o = 0; o < O; o++) row[o] += bk[o];
        }
        const long n = R * O;
        if (a == 1) {
            #pragma omp simd
            for (long i = 0; i < n; i++) { float z = yk[i]; yk[i] = z > 0.0f ? SC * z : SA * expm1_neg(z); }
        } else if (a == 2) {
            #pragma omp simd
            for (long i = 0; i < n; i++) yk[i] = yk[i] > 0.0f ? yk[i] : 0.0f;
        }
    }
}

/* y = act(x @ W + b) for a thin input (I small): x (K,R,I), W (K,I,O), b (K,O), y (K,R,O) */
void thin_act(const float *restrict x, const float *restrict W, const float *restrict b, float *restrict y,
              long K, long R, long I, long O, int a) {
    for (long k = 0; k < K; k++) {
        const float *Wk = W + k * I * O, *bk = b + k * O;
        float *yk = y + k * R * O;
        for (long r = 0; r < R; r++) {
            const float *xr = x + (k * R + r) * I;
            float *row = yk + r * O;
            #pragma omp simd
            for (long o = 0; o < O; o++) row[o] = bk[o];
            for (long i = 0; i < I; i++) {
                const float xi = xr[i];
                const float *wi = Wk + i * O;
                #pragma omp simd
                for (long o = 0; o < O; o++) row[o] += xi * wi[o];
            }
        }
        const long n = R * O;
        if (a == 1) {
            #pragma omp simd
            for (long i = 0; i < n; i++) { float z = yk[i]; yk[i] = z > 0.0f ? SC * z : SA * expm1_neg(z); }
        } else if (a == 2) {
            #pragma omp simd
            for (long i = 0; i < n; i++) yk[i] = yk[i] > 0.0f ? yk[i] : 0.0f;
        }
    }
}

/* g[k,r,o] *= act'(y[k,r,o]) in place (y = saved output); db[k,o] = sum_r g[k,r,o].
   Per member: the derivative in one flat loop, then the bias gradient by rows. */
void act_grad_bias(float *restrict g, const float *restrict y, float *restrict db, long K, long R, long O, int a) {
    for (long k = 0; k < K; k++) {
        float *gk = g + k * R * O;
        const float *yk = y + k * R * O;
        const long n = R * O;
        if (a == 1) {
            #pragma omp simd
            for (long i = 0; i < n; i++) gk[i] *= (yk[i] > 0.0f ? SC : yk[i] + SA);
        } else if (a == 2) {
            #pragma omp simd
            for (long i = 0; i < n; i++) gk[i] = yk[i] > 0.0f ? gk[i] : 0.0f;
        }
        float *dbk = db + k * O;
        #pragma omp simd
        for (long o = 0; o < O; o++) dbk[o] = 0.0f;
        for (long r = 0; r < R; r++) {
            const float *gr = gk + r * O;
            #pragma omp simd
            for (long o = 0; o < O; o++) dbk[o] += gr[o];
        }
    }
}

"""

FLAGS = ["-O3", "-march=native", "-mprefer-vector-width=512", "-fno-math-errno", "-fno-trapping-math", "-ffp-contract=fast",
         "-fopenmp-simd", "-shared", "-fPIC"]

_lib = None
_tried = False
_reason = ""


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "sm_learner"


def _cpu_key() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return line
    except OSError:
        pass
    import platform
    return platform.processor() + platform.machine()


def _build(cc: str) -> Path:
    try:
        return _build_with(cc, FLAGS)
    except subprocess.CalledProcessError:  # e.g. not x86: no -mprefer-vector-width
        return _build_with(cc, [f for f in FLAGS if not f.startswith("-mprefer")])


def _build_with(cc: str, flags: list) -> Path:
    key = hashlib.sha256("\0".join([_SOURCE, cc, *flags, _cpu_key()]).encode()).hexdigest()[:16]
    out = _cache_dir() / f"kernels-{key}.so"
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        src = Path(tmp) / "k.c"
        src.write_text(_SOURCE)
        so = Path(tmp) / "k.so"
        subprocess.run([cc, *flags, str(src), "-o", str(so)], check=True, capture_output=True, timeout=120)
        os.replace(so, out)  # atomic: concurrent builders each install a complete file
    return out


def load():
    """The compiled kernel library (ctypes), or None when unavailable (reason in :func:`reason`)."""
    global _lib, _tried, _reason
    if _tried:
        return _lib
    _tried = True
    if os.environ.get("SM_LEARNER_KERNELS", "1") in ("0", "off", "false", "no"):
        _reason = "disabled by SM_LEARNER_KERNELS=0"
        return None
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        _reason = "no C compiler found"
        return None
    try:
        lib = ctypes.CDLL(str(_build(cc)))
    except (OSError, subprocess.SubprocessError) as exc:
        err = getattr(exc, "stderr", b"") or b""
        _reason = f"kernel build failed: {exc} {err.decode(errors='replace')[:200]}"
        return None
    L, P, I = ctypes.c_long, ctypes.c_void_p, ctypes.c_int
    lib.bias_act.argtypes = [P, P, L, L, L, I]
    lib.thin_act.argtypes = [P, P, P, P, L, L, L, L, I]
    lib.act_grad_bias.argtypes = [P, P, P, L, L, L, I]
    for f in (lib.bias_act, lib.thin_act, lib.act_grad_bias):
        f.restype = None
    _lib = lib
    _reason = "compiled C kernels"
    return lib


def reason() -> str:
    """Why :func:`load` gave what it gave (for the Trainer's log line)."""
    return _reason


def _ptr(t: torch.Tensor) -> int:
    return t.data_ptr()


def bias_act_(lib, y: torch.Tensor, b: torch.Tensor, act: str | None) -> torch.Tensor:
    """In place: y = act(y + b); y (K, R, O) contiguous float32, b (K, 1, O)."""
    K, R, O = y.shape
    lib.bias_act(_ptr(y), _ptr(b), K, R, O, ACT_CODES[act])
    return y


def thin_act(lib, x: torch.Tensor, w: torch.Tensor, b: torch.Tensor, out: torch.Tensor, act: str | None):
    """out = act(x @ w + b) as broadcast multiply-adds (x (K, R, I) with I small)."""
    K, R, I = x.shape
    lib.thin_act(_ptr(x), _ptr(w), _ptr(b), _ptr(out), K, R, I, w.shape[2], ACT_CODES[act])
    return out


def act_grad_bias_(lib, g: torch.Tensor, y: torch.Tensor, db: torch.Tensor, act: str | None) -> None:
    """In place: g *= act'(y) (y the layer's output); db = g summed over rows."""
    K, R, O = g.shape
    lib.act_grad_bias(_ptr(g), _ptr(y), _ptr(db), K, R, O, ACT_CODES[act])


def check_contiguous(*ts: torch.Tensor) -> None:
    for t in ts:
        if not t.is_contiguous() or t.dtype != torch.float32 or t.device.type != "cpu":
            raise ValueError("kernels need contiguous float32 CPU tensors")


if __name__ == "__main__":  # pragma: no cover - manual check
    print(load(), reason(), file=sys.stderr)

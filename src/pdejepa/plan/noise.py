"""Time-correlated ("coloured") Gaussian noise for sampling action sequences.

White noise makes every candidate jitter from step to step, so most of a sampling budget is
spent on sequences no good controller would play; noise whose power falls as 1/f^beta over the
horizon keeps candidates smooth (iCEM, Pinneri et al. 2020). beta = 0 is white noise, drawn
with the same calls as the paper's MPPI, so that default runs are bit-identical to it.
"""

from __future__ import annotations

import math

import torch


def coloured(shape: tuple[int, ...], beta: float, generator: torch.Generator | None = None,
             dtype: torch.dtype = torch.float32, device: torch.device | str = "cpu") -> torch.Tensor:
    """Noise of ``shape`` (..., H), unit variance at every step, power spectrum ~ 1/f^beta along
    the last axis: random Fourier coefficients of amplitude f^(-beta/2) (f cut at 1/H, the
    mean's and the Nyquist coefficient real, so that beta = 0 is white), transformed back and
    divided by their exact standard deviation."""
    gen_device = generator.device if generator is not None else device
    if beta == 0:
        return torch.randn(shape, generator=generator, device=gen_device, dtype=dtype).to(device)
    h = shape[-1]
    if h == 1:  # one step has no spectrum: white
        return torch.randn(shape, generator=generator, device=gen_device, dtype=dtype).to(device)
    f = torch.fft.rfftfreq(h, dtype=torch.float64)
    f[0] = 1.0 / h
    scale = f ** (-beta / 2)
    power = 4 * scale ** 2  # each complex coefficient's variance in the signal, times h^2
    power[0] /= 2  # the real ones' (times sqrt(2) below): half
    if h % 2 == 0:
        power[-1] /= 2
    std = math.sqrt(float(power.sum())) / h
    re, im = (torch.randn((*shape[:-1], f.numel()), generator=generator, device=gen_device, dtype=torch.float64)
              for _ in range(2))
    re, im = re * scale, im * scale
    if h % 2 == 0:  # the Nyquist coefficient is real
        im[..., -1] = 0
        re[..., -1] *= math.sqrt(2)
    im[..., 0] = 0  # so is the mean's
    re[..., 0] *= math.sqrt(2)
    return (torch.fft.irfft(torch.complex(re, im), n=h) / std).to(dtype=dtype, device=device)

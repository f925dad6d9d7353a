"""Compare a test render with a reference: Welch's t-test per pixel block, image metrics,
false-colour error maps, and a one-paragraph verdict that says where any disagreement is.

Welch's test follows Jung, Hanika & Dachsbacher, "Detecting Bias in Monte Carlo Renderers
using Welch's t-test" (JCGT 9(2), 2020): per block, the difference of the two renders' block
means over its standard error, with Welch–Satterthwaite degrees of freedom.  The block mean is
the average of independent pixel means, so its variance is the sum of the pixels' variances of
the mean over P² (see harness.stats for why this, and not the pooled sample variance).

Both renders' skewness enters each block's p-value (`block_skewness`,
harness.stats.skew_corrected_pvalue: a right-skewed block that reads too dark is less
surprising than Student's t says), and a rejection by a block whose mean is too skewed for
even that correction (SKEW_MAX) is no evidence of bias; harness.pipeline.judge re-tests
rejections at more samples (`Comparison.confirmation`), and the verdict says `cannot tell`
where no stage can decide.

An adaptively sampled render (`stopped=True`) is tested on its sums, not its pixel means:
Wald's identity makes the count-weighted difference exactly unbiased under any stopping
rule (see `stopped_difference`); its image still carries the rule's own bias, which the
metrics and error maps show.

Luminance is Rec. 709 Y = 0.2126 R + 0.7152 G + 0.0722 B (colour-science's BT.709 weights,
which are CGL's Vector3D::illum).  A RenderResult holds per-channel second moments but no cross
moments, so the luminance sample standard deviation is bounded by Σ w_c s_c (Cauchy–Schwarz;
exact when the channels are perfectly correlated, as when one path carries all three): the
test is then conservative, never anti-conservative.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import colour
import flip_evaluator
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from skimage.metrics import structural_similarity

from harness.plan import CONFIRM_FACTOR
from harness.stats import (
    POWER,
    BlockTest,
    VarianceTerm,
    block_sum,
    block_test,
    detectable_scale,
)
from renderer.fsutil import atomic_path
from renderer.imageio import tonemap_cs184
from renderer.result import RenderResult

_KR, _KB = colour.WEIGHTS_YCBCR["ITU-R BT.709"]
LUMINANCE_WEIGHTS = np.array([_KR, 1.0 - _KR - _KB, _KB])
RELMSE_EPS = 1e-2   # relMSE = mean((t − r)² / (r² + ε))
MAPE_EPS = 1e-2     # MAPE = mean(|t − r| / (|r| + ε))
MAPS = ("abs_error", "rel_error", "pvalue")  # the PNGs Comparison.write_maps writes
# Cochran's rule, with Sugden's refinement, for a mean of n draws of skewness G₁ to be near
# enough normal for a t-test: n > 28 + 25·G₁², i.e. the mean's own skewness G₁/√n below
# about 0.2.  A rejected block whose mean is more skewed than this is no evidence of bias.
SKEW_MAX = 0.2


def luminance(rgb: np.ndarray) -> np.ndarray:
    """Rec. 709 luminance of (..., 3) linear RGB."""
    return np.asarray(rgb, dtype=np.float64) @ LUMINANCE_WEIGHTS


def mean_and_variance(result: RenderResult, channels: str = "luminance"
                      ) -> tuple[np.ndarray, VarianceTerm, np.ndarray]:
    """A render's per-pixel mean, the VarianceTerm of that mean, and the pixels that have a
    variance estimate (≥ 2 samples).  channels: "luminance" → (H,W), "rgb" → (H,W,3)."""
    n = result.count.astype(np.float64)
    if channels == "rgb":
        mean, var = result.mean, result.mean_variance
        dof = np.broadcast_to((n - 1)[..., None], mean.shape)
    elif channels == "luminance":
        mean = luminance(result.mean)
        sd = np.sqrt(result.sample_variance) @ LUMINANCE_WEIGHTS
        var, dof = sd * sd / np.maximum(n, 1), n - 1
    else:
        raise ValueError(f"unknown channels {channels!r} (use 'luminance' or 'rgb')")
    return mean, VarianceTerm(var, dof), result.count >= 2


def welch_blocks(a: RenderResult, b: RenderResult, block: int = 8, alpha: float = 0.01,
                 correction: str = "holm", *, channels: str = "luminance",
                 mask: np.ndarray | None = None, rtol: float = 1e-5,
                 stopped: bool = False) -> BlockTest:
    """Welch's t-test of E[a] = E[b] per block×block pixel block; a is the render under test,
    b the reference (biases are reported relative to b).  Family-wise error rate α across all
    blocks (and channels) by Holm or Šidák.  Pixels with < 2 samples on either side, or outside
    mask, are left out.

    stopped: a chose each pixel's sample count from that pixel's own samples (adaptive
    sampling); see `stopped_difference`."""
    if a.shape != b.shape:
        raise ValueError(f"image sizes differ: {a.shape} vs {b.shape}")
    mean_b, term_b, ok_b = mean_and_variance(b, channels)
    if stopped:
        diff, terms, ref = stopped_difference(a, b, channels)
        ok_a = a.count >= 2
    else:
        mean_a, term_a, ok_a = mean_and_variance(a, channels)
        diff, terms, ref = mean_a - mean_b, [term_a, term_b], mean_b
    keep = ok_a & ok_b if mask is None else ok_a & ok_b & mask
    return block_test(diff, terms, ref=ref, block=block, mask=keep, rtol=rtol, alpha=alpha,
                      correction=correction)


def stopped_difference(a: RenderResult, b: RenderResult, channels: str = "luminance"
                       ) -> tuple[np.ndarray, list[VarianceTerm], np.ndarray]:
    """The per-pixel difference to test when a's sample counts come from a stopping rule.

    Its pixel means are biased by the rule (a pixel whose first batch happens to look
    converged stops there, dark or bright; one whose batch is all zero stops at 0), and so
    is each pixel's own sample variance (the rule stops when it is small).  Its sums are
    not: for a stopping time n of i.i.d. samples x with mean μ, S − n·μ is a martingale
    stopped at n, so E[S − n·μ] = 0 (Wald's identity) and Var = E[Σ (x − μ)²] (its
    quadratic variation).  So each pixel contributes S − n·mean_b (its difference of means
    weighted by its count), with variance Σ (x − mean_b)² = sum_sq − 2·mean_b·S +
    n·mean_b² (deviations from the reference's mean, independent of a) plus n²·var(mean_b).
    Both are exact under any stopping rule, so the test needs no allowance for the rule's
    bias.  Returns (diff, [a's and b's VarianceTerm], the reference to weigh biases
    against), all divided by a's largest count; for a fixed-count render the weights are
    equal.  Luminance: √ of the quadratic variation is bounded by Σ w_c √(its channel
    sums) (Minkowski), conservative as in `mean_and_variance`."""
    mean_b, term_b, _ = mean_and_variance(b, channels)
    n = a.count.astype(np.float64)
    scale = max(float(n.max()), 1.0)
    qv = np.maximum(a.sum_sq - 2.0 * b.mean * a.sum + n[..., None] * b.mean**2, 0.0)
    if channels == "luminance":
        s, qv, n_c = a.sum @ LUMINANCE_WEIGHTS, (np.sqrt(qv) @ LUMINANCE_WEIGHTS) ** 2, n
    else:
        s, n_c = a.sum, n[..., None]
    w = n_c / scale
    terms = [VarianceTerm(qv / scale**2, n_c - 1), VarianceTerm(w * w * term_b.var, term_b.dof)]
    return (s - n_c * mean_b) / scale, terms, w * mean_b


def sample_k3(result: RenderResult) -> np.ndarray | None:
    """Per pixel (H,W), the unbiased third cumulant of one sample's luminance
    (RenderResult.luminance_k3, whose weights are LUMINANCE_WEIGHTS); None when the render
    has no luminance moments (another tool's render)."""
    return result.luminance_k3()


def block_skewness(test: RenderResult, welch: BlockTest, stopped: bool = False,
                   ref: RenderResult | None = None) -> np.ndarray | None:
    """Per block (Hb,Wb), the skewness of the block's summed luminance difference
    (test − ref): its third cumulant over its variance (welch.var_sum, both renders'
    shares) to the 3/2.

    Third cumulants of independent terms add, and negation flips their sign, so the
    difference's is the test's share minus the reference's.  A pixel mean of n samples
    has k3/n² (`sample_k3`); in the count-weighted difference of a stopped test (see
    `stopped_difference`) the test's pixel has n·k3/N³ for the largest count N
    (approximately: the stopping rule shapes the samples it keeps) and the reference's
    mean, weighted by w = n/N, w³·k3_ref/n_ref².  A right-skewed reference that has not
    drawn its rare paths reads too dark, so its share makes the difference's *too bright*
    tail the heavy one (negative skewness), which skew_corrected_pvalue widens.  None when
    the test render has no moments; a reference without them (`sample_k3`) adds nothing."""
    k3 = sample_k3(test)
    if k3 is None or test.shape != welch.shape:
        return None
    n = test.count.astype(np.float64)
    top = max(float(n.max()), 1.0)
    share = n * k3 / top**3 if stopped else k3 / np.maximum(n, 1) ** 2
    k3_ref = sample_k3(ref) if ref is not None and ref.shape == welch.shape else None
    if k3_ref is not None:
        w = n / top if stopped else 1.0
        share = share - w**3 * k3_ref / np.maximum(ref.count, 1).astype(np.float64) ** 2
    third = block_sum(share, welch.block, welch.mask)
    var = welch.var_sum
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(var > 0, third / var**1.5, 0.0)


def metrics(test_mean: np.ndarray, ref_mean: np.ndarray) -> dict[str, float]:
    """Image metrics of a test HDR image against a reference, both (H,W,3) linear radiance.

    mse, relmse (ε = RELMSE_EPS), mape (ε = MAPE_EPS): on radiance, averaged over pixels and
    channels.  psnr (dB, peak 1), ssim, flip (LDR, mean): on the CS184 tone curve before
    quantization, so they are not floored by 8-bit steps."""
    t = np.asarray(test_mean, dtype=np.float64)
    r = np.asarray(ref_mean, dtype=np.float64)
    if t.shape != r.shape:
        raise ValueError(f"image sizes differ: {t.shape} vs {r.shape}")
    err = t - r
    t_ldr, r_ldr = tonemap_cs184(t), tonemap_cs184(r)
    mse_ldr = float(np.mean((t_ldr.astype(np.float64) - r_ldr) ** 2))
    win = min(7, *(s - (s + 1) % 2 for s in t.shape[:2]))   # odd, ≤ the smaller side
    ssim = (float(structural_similarity(r_ldr, t_ldr, channel_axis=-1, data_range=1.0,
                                        win_size=win)) if win >= 3 else math.nan)
    _, flip, _ = flip_evaluator.evaluate(np.ascontiguousarray(r_ldr),
                                         np.ascontiguousarray(t_ldr), "LDR", applyMagma=False)
    return {
        "mse": float(np.mean(err**2)),
        "relmse": float(np.mean(err**2 / (r * r + RELMSE_EPS))),
        "mape": float(np.mean(np.abs(err) / (np.abs(r) + MAPE_EPS))),
        "psnr": math.inf if mse_ldr == 0 else 10.0 * math.log10(1.0 / mse_ldr),
        "ssim": ssim,
        "flip": float(flip),
    }


def error_map_png(path: str | os.PathLike, values: np.ndarray, *, cmap: str = "magma",
                  vmin: float = 0.0, vmax: float | None = None, label: str = "",
                  threshold: float | None = None, outline: np.ndarray | None = None,
                  block: int = 8) -> None:
    """A false-colour map of values (H,W) with a colour bar, written atomically.  threshold
    draws a line on the colour bar (e.g. the rejection level); outline (Hb,Wb) bool draws a box
    around each marked block×block block."""
    values = np.asarray(values, dtype=np.float64)
    h, w = values.shape
    if vmax is None:
        finite = values[np.isfinite(values)]
        vmax = float(finite.max()) if finite.size and finite.max() > vmin else vmin + 1.0
    fig = Figure(figsize=(6.0, 6.0 * h / w + 0.9), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.02, 0.22, 0.96, 0.76))
    im = ax.imshow(values, cmap=cmap, vmin=vmin, vmax=vmax, interpolation="nearest")
    ax.set_axis_off()
    if outline is not None:
        for by, bx in np.argwhere(outline):
            ax.add_patch(Rectangle((bx * block - 0.5, by * block - 0.5), block, block,
                                   fill=False, edgecolor="cyan", linewidth=1.0))
    cax = fig.add_axes((0.1, 0.1, 0.8, 0.04))
    bar = fig.colorbar(im, cax=cax, orientation="horizontal")
    bar.set_label(label)
    if threshold is not None:
        bar.ax.axvline(threshold, color="cyan", linewidth=2.0)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")


@dataclass
class Comparison:
    """A comparison of one test render with a reference: the block test, the metrics, and
    the two mean images (kept for the error maps)."""

    welch: BlockTest
    metrics: dict[str, float]
    test_mean: np.ndarray = field(repr=False)
    ref_mean: np.ndarray = field(repr=False)
    channels: str = "luminance"
    stopped: bool = False  # pixels weighted by their sample counts (see welch_blocks)
    spp: int = 0           # the test render's largest sample count
    skewness: np.ndarray | None = field(default=None, repr=False)  # block_skewness
    # The next stage of harness.pipeline.judge, when this test rejected or could not see
    # the target bias (underpowered: {"detectable_bias", "target_bias"}): the same
    # comparison at more samples under fresh seeds; or, where that stage was beyond the
    # sample budget, the spp it would have needed (over_budget).
    confirmation: Comparison | None = None
    over_budget: int | None = None
    underpowered: dict | None = None

    @property
    def verdict(self) -> str:
        """The next stage's verdict where one ran (after a rejection, or for power);
        otherwise `consistent` unless the test rejects.  A rejection without a next stage is
        `biased` when some rejected block's mean is near enough to normal for the test to
        hold (|skewness| ≤ SKEW_MAX); otherwise `cannot tell`, with the spp that would
        decide (`needed_spp`)."""
        if self.confirmation is not None:
            return self.confirmation.verdict
        if not self.welch.reject:
            return "consistent"
        return "cannot tell" if self.needed_spp is not None else "biased"

    @property
    def skewed_blocks(self) -> np.ndarray:
        """(Hb,Wb): blocks whose mean is too skewed for a normal-theory test."""
        if self.skewness is None:
            return np.zeros(self.welch.npix.shape, dtype=bool)
        return np.abs(self.skewness) > SKEW_MAX

    @property
    def needed_spp(self) -> int | None:
        """The spp at which this test could decide, where it cannot: the confirmation's
        (beyond the budget), or where every rejected block is too skewed, the spp at which
        the worst of them would reach SKEW_MAX (a mean's skewness falls as 1/√n), rounded up
        to a power of two."""
        if self.over_budget is not None:
            return self.over_budget
        rejected = self.welch.rejected_blocks
        if not rejected.any() or (rejected & ~self.skewed_blocks).any():
            return None
        worst = float(np.abs(self.skewness[rejected]).max())
        return int(2 ** math.ceil(math.log2(self.spp * (worst / SKEW_MAX) ** 2)))

    def detectable_bias(self, keep: np.ndarray) -> float | None:
        """The transport-only bias (every pixel outside `keep`, those that see a light,
        darker by b) that this stage's test finds with probability stats.POWER; None
        where even 100% would not be found, or no tested pixel is lit by transport.

        A bias b moves block k's mean difference by b times the block's mean reference
        luminance outside `keep`, against the block's standard error as the test
        estimated it (`harness.stats.detectable_scale`).  So it speaks for this render's
        noise: where a heavy tail leaves the block variances too small it is too hopeful
        (harness.bench.injected measures that); a light's edge pixels that `keep` missed
        count as transport, a few pixels, also hopeful; and for an adaptive render the
        test's count weights are left out.  Luminance tests only (the report's and the
        gates')."""
        wt = self.welch
        if wt.tested.ndim != 2:
            return None
        y = np.where(keep, 0.0, luminance(self.ref_mean))
        shift = block_sum(y, wt.block, wt.mask) / np.maximum(wt.npix, 1)
        return detectable_scale(np.where(wt.tested, shift, 0.0), wt.se, wt.alpha, wt.n_tests)

    def stages(self) -> list[Comparison]:
        """This stage and every confirmation after it, in order."""
        chain = [self]
        while chain[-1].confirmation is not None:
            chain.append(chain[-1].confirmation)
        return chain

    @property
    def final(self) -> Comparison:
        """The stage whose figures decide: the confirmation where one ran."""
        return self.confirmation.final if self.confirmation is not None else self

    def region(self) -> dict | None:
        """Where the rejected blocks are and the relative bias inside them."""
        box = self.welch.bbox()
        if box is None:
            return None
        bias, se = self.welch.region_bias(self.welch.rejected_blocks)
        return {"bbox": box, "relative_bias": bias, "relative_bias_se": se}

    def summary(self) -> str:
        """One paragraph: the verdict, where the disagreement is and how large, the metrics;
        with confirmation stages, what each earlier one found and what the last made of
        it."""
        chain = self.stages()
        last = chain[-1]
        if last is self:
            return self._single_summary()
        history = "; ".join(c._history() for c in chain[:-1])
        rejected = any(c.welch.reject for c in chain[:-1])
        if last.verdict == "consistent":
            why = (": the earlier rejections were the noise of a heavy-tailed estimator, not "
                   "a bias" if rejected else "")
            return (f"CONSISTENT after {'confirmation' if rejected else 'more samples'}: "
                    f"{history}; re-tested at {last.spp} spp under fresh seeds, nothing "
                    f"rejects (smallest adjusted p = {last.welch.p_family:.2g}){why}. "
                    f"{last._stage_summary(verdict=False)}")
        if last.verdict == "cannot tell":
            return f"{last._single_summary()} (Before that, {history}.)"
        return (f"{last._stage_summary()} {'Confirmed' if rejected else 'Before that'}: "
                f"{history}, and this test, at {last.spp} spp under fresh seeds, rejects.")

    def _history(self) -> str:
        """What this stage found, as the summary of a later one tells it."""
        if self.welch.reject:
            return (f"at {self.spp} spp {int(self.welch.rejected.sum())} of "
                    f"{self.welch.n_tests} tests rejected (smallest adjusted p = "
                    f"{self.welch.p_family:.2g})")
        # a stage that did not reject has a next stage only when judge marked it short
        seen, target = self.underpowered["detectable_bias"], self.underpowered["target_bias"]
        could = f"{seen:.1%}" if seen is not None else "not even 100%"
        return (f"at {self.spp} spp nothing rejected, but that test sees a transport bias "
                f"of {could} with {POWER:.0%} power, short of the {target:.0%} it must see")

    def _single_summary(self) -> str:
        """This stage's paragraph, as if it were the only one."""
        wt = self.welch
        if self.verdict != "cannot tell":
            return self._stage_summary()
        found = (f"At {self.spp} spp {int(wt.rejected.sum())} of {wt.n_tests} tests reject "
                 f"(smallest adjusted p = {wt.p_family:.2g})")
        if self.over_budget is not None:
            why = (f"A rejection counts only when a render at {CONFIRM_FACTOR}× the samples "
                   f"under fresh seeds confirms it, here {self.over_budget} spp, which is "
                   f"beyond this run's sample budget: re-run at -s {self.over_budget}.")
        else:
            worst = float(np.abs(self.skewness[wt.rejected_blocks]).max())
            why = (f"Every rejected block's mean is too skewed for the test to hold "
                   f"(skewness up to {worst:.2g}, above {SKEW_MAX:g}): a heavy-tailed "
                   f"estimator whose block has not yet drawn its rare bright paths reads "
                   f"too dark with too small a variance.  At about -s {self.needed_spp} "
                   f"the test could decide.")
        return f"CANNOT TELL: {found}. {why} {self._stage_summary(verdict=False)}"

    def _stage_summary(self, verdict: bool = True) -> str:
        """This stage alone; verdict=False leaves out its first sentence (the verdict)."""
        wt = self.welch
        h, w = wt.shape
        weighted = ", pixels weighted by their sample counts" if self.stopped else ""
        test = (f"Welch's t-test on {wt.block}×{wt.block} blocks of {self.channels}{weighted}, "
                f"{wt.correction.capitalize()} family-wise α = {wt.alpha:g}")
        if wt.reject:
            reg = self.region()
            x0, y0, x1, y1 = reg["bbox"]
            bias = reg["relative_bias"]
            text = (f"BIASED: {int(wt.rejected.sum())} of {wt.n_tests} tests "
                    f"({wt.fraction_rejected:.1%}) reject ({test}; smallest adjusted "
                    f"p = {wt.p_family:.2g}). The rejected blocks lie in x {x0}–{x1 - 1}, "
                    f"y {y0}–{y1 - 1} of the {w}×{h} image (row 0 = top); there the test "
                    f"render is {abs(bias):.1%} too {'dark' if bias < 0 else 'bright'} "
                    f"({bias:+.2%} ± {reg['relative_bias_se']:.2%}).")
        else:
            text = (f"CONSISTENT: no block rejects ({test}, {wt.n_tests} tests; smallest "
                    f"adjusted p = {wt.p_family:.2g}).")
        overall, overall_se = wt.region_bias()
        m = self.metrics
        text = text if verdict else ""
        return (f"{text} Whole image: {overall:+.2%} ± {overall_se:.2%} against the reference. "
                f"MSE {m['mse']:.3g}, relMSE {m['relmse']:.3g}, MAPE {m['mape']:.3g}, "
                f"PSNR {m['psnr']:.1f} dB, SSIM {m['ssim']:.4f}, "
                f"FLIP {m['flip']:.4f}.").strip()

    def to_dict(self) -> dict:
        """The verdict and figures as plain JSON-able values."""
        wt = self.welch
        overall, overall_se = wt.region_bias()
        return {"verdict": self.verdict, "p_family": wt.p_family, "alpha": wt.alpha,
                "correction": wt.correction, "block": wt.block, "channels": self.channels,
                "count_weighted": self.stopped,
                "n_tests": wt.n_tests, "n_rejected": int(wt.rejected.sum()),
                "fraction_rejected": wt.fraction_rejected, "region": self.region(),
                "relative_bias": overall, "relative_bias_se": overall_se,
                "metrics": dict(self.metrics), "spp": self.spp,
                "confirmation": (self.confirmation.to_dict()
                                 if self.confirmation is not None else None),
                "underpowered": self.underpowered,
                "needed_spp": self.needed_spp,
                "max_block_skewness": (float(np.abs(self.skewness).max())
                                       if self.skewness is not None else None)}

    def write_maps(self, folder: str | os.PathLike, prefix: str = "") -> dict[str, Path]:
        """Write abs_error.png (|ΔY|), rel_error.png (signed ΔY / (Y_ref + ε): blue = too
        dark, red = too bright) and pvalue.png (−log10 adjusted p, line and boxes at the
        rejection level) into folder; returns their paths by name."""
        folder = Path(folder)
        dy = luminance(self.test_mean) - luminance(self.ref_mean)
        rel = dy / (np.abs(luminance(self.ref_mean)) + MAPE_EPS)
        lim = float(np.quantile(np.abs(rel), 0.99)) or 1e-3
        wt = self.welch
        p = wt.p_map()
        p = p if p.ndim == 2 else p.min(axis=-1)
        logp = -np.log10(np.maximum(p, 1e-16))
        thr = -math.log10(wt.alpha)
        paths = {name: folder / f"{prefix}{name}.png" for name in MAPS}
        error_map_png(paths["abs_error"], np.abs(dy), cmap="magma", label="|ΔY| (radiance)")
        error_map_png(paths["rel_error"], rel, cmap="RdBu_r", vmin=-lim, vmax=lim,
                      label=f"ΔY / (Y_ref + {MAPE_EPS:g})")
        error_map_png(paths["pvalue"], logp, cmap="viridis", vmax=max(2 * thr, logp.max()),
                      label=f"−log10 adjusted p ({wt.correction}); line: α = {wt.alpha:g}",
                      threshold=thr, outline=wt.rejected_blocks, block=wt.block)
        return paths


def compare(test: RenderResult, ref: RenderResult, *, block: int = 8, alpha: float = 0.01,
            correction: str = "holm", channels: str = "luminance",
            mask: np.ndarray | None = None, stopped: bool = False,
            measure: bool = True) -> Comparison:
    """Welch's block test and the metrics of test against ref, in one Comparison.  stopped:
    test is adaptively sampled (see welch_blocks); the metrics still compare its image.
    measure=False leaves the metrics out (a benchmark that needs only verdicts)."""
    welch = welch_blocks(test, ref, block, alpha, correction, channels=channels, mask=mask,
                         stopped=stopped)
    skew = block_skewness(test, welch, stopped, ref) if channels == "luminance" else None
    if skew is not None:
        welch = welch.skew_corrected(skew)
    return Comparison(welch, metrics(test.mean, ref.mean) if measure else {}, test.mean,
                      ref.mean, channels,
                      stopped, spp=int(test.count.max(initial=0)), skewness=skew)


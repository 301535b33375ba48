"""Small PNG plots for asset metadata and the fleet report (matplotlib, Agg backend)."""
from __future__ import annotations

import base64
import io

import polars as pl

TERMS = [("p_mr_kw", "motion resistance"), ("p_grade_kw", "grade"), ("p_inertia_kw", "inertia"),
         ("p_drag_kw", "drag"), ("p_drawbar_kw", "drawbar")]


def _fig(w=8.0, h=3.0):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(w, h), dpi=90)
    return plt, fig, ax


def _png(plt, fig) -> bytes:
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def power_png(power: pl.DataFrame, max_points: int = 4000) -> bytes:
    """Per-term power and the measured drivewheel power over the mission (kW vs minutes)."""
    plt, fig, ax = _fig()
    if power.height:
        step = max(1, power.height // max_points)
        p = power.gather_every(step)
        t_min = (p["utc"] - p["utc"][0]).dt.total_seconds() / 60
        for col, label in TERMS:
            if col in p.columns and p[col].abs().max():
                ax.plot(t_min, p[col], lw=0.6, label=label)
        if "p_mobility_sigma_kw" in p.columns and p["p_mobility_sigma_kw"].null_count() < p.height:
            # issue 16: the 95 % band of P_mobility (± 1.96 σ, kinematics and vehicle tolerances)
            mid = p["p_mobility_kw"].to_numpy()
            half = 1.96 * p["p_mobility_sigma_kw"].fill_null(float("nan")).to_numpy()
            ax.fill_between(t_min, mid - half, mid + half, color="0.6", alpha=0.45, lw=0, label="95 % band")
        ax.plot(t_min, p["p_mobility_kw"], lw=0.9, color="k", label="mobility (sum)")
        if p["p_drivewheel_kw"].null_count() < p.height:
            ax.plot(t_min, p["p_drivewheel_kw"], lw=0.7, color="r", alpha=0.7, label="measured (CAN)")
        ax.legend(fontsize=7, ncol=4, loc="upper right")
    ax.set_xlabel("time (min)")
    ax.set_ylabel("power at the wheels (kW)")
    ax.grid(alpha=0.3)
    return _png(plt, fig)


def exceedance_png(curves: dict[str, pl.DataFrame]) -> bytes:
    """"Percent of time power greater than" curves (thesis Fig. 55/60-63), one per label."""
    plt, fig, ax = _fig(6, 3.2)
    for label, e in curves.items():
        ax.plot(e["p_kw"], 100 * e["share_greater"], lw=1, label=label)
    ax.set_xlabel("power (kW)")
    ax.set_ylabel("% of time power greater than")
    ax.grid(alpha=0.3)
    if 0 < len(curves) <= 12:
        ax.legend(fontsize=6)
    return _png(plt, fig)


def md_image(png: bytes, alt: str = "plot") -> str:
    return f"![{alt}](data:image/png;base64,{base64.b64encode(png).decode()})"

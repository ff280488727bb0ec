"""Draw the anchor layout and leg numbering of a config: docs/leg-numbering.png.

Usage: .venv/bin/python scripts/leg_numbering.py [CONFIG.toml] [OUT.png]
"""

from __future__ import annotations

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from hil.config import load_config
from hil.geometry import Platform, base_anchor_angles_deg, platform_anchor_angles_deg


def main() -> None:
    config = load_config(sys.argv[1] if len(sys.argv) > 1 else None)
    out = sys.argv[2] if len(sys.argv) > 2 else "docs/leg-numbering.png"
    pl = Platform.from_config(config)
    fig, ax = plt.subplots(figsize=(6.4, 6.4))
    t = np.linspace(0, 2 * np.pi, 200)
    rb, rp = config.geometry.base_radius_m, config.geometry.platform_radius_m
    ax.plot(rb * np.cos(t), rb * np.sin(t), color="0.6", lw=1, label="base circle")
    ax.plot(rp * np.cos(t), rp * np.sin(t), color="tab:orange", lw=1, ls="--", label="top circle")
    ba = base_anchor_angles_deg(config.geometry)
    pa = platform_anchor_angles_deg(config.geometry)
    for i in range(6):
        b, p = pl.base[i], pl.plat[i]
        ax.annotate("", xy=p[:2], xytext=b[:2],
                    arrowprops={"arrowstyle": "->", "color": "tab:blue", "lw": 1.5})
        mid = (b[:2] + p[:2]) / 2
        ax.text(*mid * 0.82, f"{i + 1}", fontsize=13, weight="bold", ha="center", va="center",
                color="tab:blue")
        ax.plot(*b[:2], "ks")
        ax.text(*(b[:2] * 1.13), f"B{i + 1}\n{ba[i]:g}°", ha="center", va="center", fontsize=8)
        ax.plot(*p[:2], "o", color="tab:orange")
        ax.text(*(p[:2] * 0.88), f"P{i + 1}\n{pa[i]:g}°", ha="center", va="center", fontsize=8,
                color="tab:orange")
    ax.annotate("", xy=(0.07, 0), xytext=(0, 0), arrowprops={"arrowstyle": "->"})
    ax.annotate("", xy=(0, 0.07), xytext=(0, 0), arrowprops={"arrowstyle": "->"})
    ax.text(0.075, -0.012, "x", fontsize=10)
    ax.text(-0.015, 0.075, "y", fontsize=10)
    ax.set_title("Leg i joins base anchor Bi to top anchor Pi (seen from above, z up)")
    ax.set_aspect("equal")
    ax.set_xlim(-0.27, 0.27)
    ax.set_ylim(-0.27, 0.27)
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()

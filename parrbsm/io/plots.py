"""Plot helpers shared by the validation scripts (matplotlib, headless)."""


def work_precision_axes(ax, title):
    """Label a log-log plot of error against the wall time of the time loop."""
    ax.set_xlabel("wall time of the time loop [s]")
    ax.set_ylabel("error against the analytic solution")
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)


def save(fig, path):
    """Lay out, write as PNG and release the figure."""
    import matplotlib.pyplot as plt
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

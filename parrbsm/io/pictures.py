"""Pictures of a result (`parrbsm plot`): the blocks of a frame as filled polygons coloured by a
field, force chains, cracks; the energy ledger over time; animations over the frames.

Every picture reads one frame at a time (io/resultfile.py), so its memory is that of a frame. The
blocks are one PolyCollection per vertex count, each over an (n_k, k, 2) array of the frame's
vertices (no padding, no per-block Python objects of our own), sharing one colour scale, which
draws 10^6 blocks in seconds. Force chains are lines between the centroids
of the two blocks of each contact pair, their width the pair's total normal force; cracks are the
edges of bonds with a broken Gauss point, drawn where they are now (carried with the lower-id
block).
"""

import math
import os
import sys
from pathlib import Path

import numpy as np

from ..errors import CaseError
from .paths import check_target
from .results import energy_error, energy_terms

COLORS = ("velocity", "displacement", "rotation", "stress", "damage", "material", "rank")
UNITS = {"velocity": "|v| [m/s]", "displacement": "|u| [m]", "rotation": "rotation [deg]",
         "stress": "von Mises stress [Pa]", "damage": "damage of the most damaged interface",
         "material": "material", "rank": "rank"}


def _mpl():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def polygon_groups(offsets):
    """[(k, blocks with k vertices, (n_k, k) vertex indices)] for the blocks' vertex counts."""
    counts = np.diff(offsets)
    groups = []
    for k in np.unique(counts):
        blocks = np.flatnonzero(counts == k)
        groups.append((int(k), blocks, offsets[blocks][:, None] + np.arange(k)))
    return groups


def frame_vertices(rf, f):
    verts = rf.frame("vertices", f)
    if verts is None:
        raise CaseError(rf.path, "output.vertices", "holds no vertices ([output] vertices = false): nothing to draw")
    return verts


def block_values(rf, f, color):
    """The value per block that `color` shows in frame f (a CaseError if the result lacks it)."""
    if color == "material":
        return rf.material.astype(float)
    if color == "stress":
        s = rf.frame("block_stress", f)
        if s is None:
            raise CaseError("command line", "--color", f"{rf.path.name} has no block stresses (written unless "
                            "[output] stresses = false, and only with the blocks and, in a bonded scene, the "
                            "interfaces); choose one of velocity, displacement, rotation, damage, material, rank")
        sxx, syy, sxy = s[:, 0], s[:, 1], s[:, 2]
        return np.sqrt(sxx * sxx - sxx * syy + syy * syy + 3.0 * sxy * sxy)
    if color == "damage":
        d = rf.frame("block_damage", f)
        if d is None:
            raise CaseError("command line", "--color", f"{rf.path.name} has no damage (it comes with bonds that "
                            "break); choose one of velocity, displacement, rotation, stress, material, rank")
        return d
    name = {"velocity": "velocity", "displacement": "position", "rotation": "rotation", "rank": "rank"}[color]
    data = rf.frame(name, f)
    if data is None:
        raise CaseError("command line", "--color", f"{rf.path.name} has no {name} frames ([output] blocks = false)")
    if color == "velocity":
        return np.hypot(data[:, 0], data[:, 1])
    if color == "displacement":
        return np.hypot(*(data - rf.centroid0).T)
    if color == "rotation":
        return np.degrees(data)
    return data.astype(float)


def force_chains(rf, f):
    """(segments (k, 2, 2), force (k,)): per contact pair, its total normal force drawn from the
    centroid of each block to the pair's force-weighted contact point; a block much larger than
    the median (a ground, a wall) keeps only its contact point. None without contacts."""
    c = rf.contacts(f)
    pos = rf.frame("position", f)
    if c is None or pos is None or len(c[0]) == 0:
        return None
    blocks, point, fn = c[0], c[1], c[3]
    key = np.minimum(blocks[:, 0], blocks[:, 1]) * rf.nblocks + np.maximum(blocks[:, 0], blocks[:, 1])
    pairs, inv = np.unique(key, return_inverse=True)
    inv = inv.ravel()
    force = np.bincount(inv, weights=fn, minlength=len(pairs))
    keep = force > 0
    w = np.where(force > 0, force, 1.0)
    mid = np.stack([np.bincount(inv, weights=fn * point[:, d], minlength=len(pairs)) / w for d in (0, 1)], axis=1)
    large = rf.radius > 3.0 * np.median(rf.radius)
    seg, width = [], []
    for end in (pairs // rf.nblocks, pairs % rf.nblocks):
        show = keep & ~large[end]
        seg.append(np.stack([pos[end[show]], mid[show]], axis=1))
        width.append(force[show])
    return np.concatenate(seg), np.concatenate(width)


def cracks(rf, f):
    """(segments (k, 2, 2), fully broken (k,) bool) of the bonds with a broken Gauss point in frame
    f, their edges carried with block a's rigid motion; None without bond state."""
    intact = rf.frame("intact", f)
    pos, rot = rf.frame("position", f), rf.frame("rotation", f)
    if intact is None or pos is None or not (intact < 2).any():
        return None
    k = np.flatnonzero(intact < 2)
    n, L, mid = rf.interface_normal[k], rf.interface_length[k], rf.interface_midpoint[k]
    t = np.stack([-n[:, 1], n[:, 0]], axis=1)
    a = rf.interface_blocks[k, 0]
    c, s = np.cos(rot[a]), np.sin(rot[a])
    ends = []
    for sign in (-0.5, 0.5):
        r = mid + sign * L[:, None] * t - rf.centroid0[a]
        ends.append(np.stack([pos[a, 0] + c * r[:, 0] - s * r[:, 1], pos[a, 1] + s * r[:, 0] + c * r[:, 1]], axis=1))
    return np.stack(ends, axis=1), intact[k] == 0


class FramePicture:
    """One figure of a frame; `draw(f)` redraws it for another frame (animations)."""

    def __init__(self, rf, color="velocity", contacts=False, show_cracks=False, zoom=None, size=(1200, 900)):
        from matplotlib.collections import LineCollection, PolyCollection
        plt = _mpl()
        self.rf, self.color, self.contacts, self.show_cracks, self.zoom = rf, color, contacts, show_cracks, zoom
        self.fig, self.ax = plt.subplots(figsize=(size[0] / 100.0, size[1] / 100.0), dpi=100)
        self.ax.set_aspect("equal")
        self.ax.set_xlabel("x [m]")
        self.ax.set_ylabel("y [m]")
        edge = 0.2 if rf.nblocks <= 20000 else 0.0  # edges would hide small blocks
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize
        categorical = color in ("material", "rank")
        self.cmap = plt.get_cmap("tab10" if categorical else "viridis")
        self.norm = Normalize()
        self.groups = polygon_groups(rf.offsets)
        # closed polygons copy every vertex once more: only where edges are drawn
        self.blocks = [PolyCollection(np.zeros((0, k, 2)), closed=edge > 0, cmap=self.cmap, norm=self.norm,
                                      edgecolors="0.25", linewidths=edge) for k, _, _ in self.groups]
        for coll in self.blocks:
            self.ax.add_collection(coll)
        from mpl_toolkits.axes_grid1 import make_axes_locatable
        cax = make_axes_locatable(self.ax).append_axes("right", size="3%", pad=0.1)
        self.bar = self.fig.colorbar(ScalarMappable(norm=self.norm, cmap=self.cmap), cax=cax, label=UNITS[color])
        self.chains = LineCollection([], colors="k", zorder=3)
        self.ax.add_collection(self.chains)
        self.cracked = LineCollection([], zorder=4)
        self.ax.add_collection(self.cracked)

    def draw(self, f):
        rf = self.rf
        verts = frame_vertices(rf, f)
        values = block_values(rf, f, self.color)
        for coll, (k, blocks, idx) in zip(self.blocks, self.groups):
            coll.set_verts(verts[idx])
            coll.set_array(values[blocks])
        if self.color in ("material", "rank"):
            top = max(float(values.max()), 1.0) if values.size else 1.0
            self.norm.vmin, self.norm.vmax = -0.5, top + 0.5
        else:
            lo, hi = (float(values.min()), float(values.max())) if values.size else (0.0, 1.0)
            self.norm.vmin, self.norm.vmax = lo, (hi if hi > lo else lo + 1e-300 + abs(lo) * 1e-12)
        self.bar.update_normal(self.bar.mappable)
        if self.contacts:
            chains = force_chains(rf, f)
            if chains is not None:
                seg, force = chains
                self.chains.set_segments(seg)
                self.chains.set_linewidths(0.3 + 3.0 * force / force.max())
            else:
                self.chains.set_segments([])
        if self.show_cracks:
            cr = cracks(rf, f)
            if cr is not None:
                seg, full = cr
                self.cracked.set_segments(seg)
                self.cracked.set_color(np.where(full[:, None], [[0.85, 0.0, 0.0, 1.0]], [[1.0, 0.55, 0.0, 1.0]]))
                self.cracked.set_linewidth(1.5)
            else:
                self.cracked.set_segments([])
        if self.zoom is not None:
            x0, y0, x1, y1 = self.zoom
            self.ax.set_xlim(x0, x1)
            self.ax.set_ylim(y0, y1)
        else:
            (x0, y0), (x1, y1) = verts.min(axis=0), verts.max(axis=0)
            pad = 0.02 * max(x1 - x0, y1 - y0, 1e-12)
            self.ax.set_xlim(x0 - pad, x1 + pad)
            self.ax.set_ylim(y0 - pad, y1 + pad)
        extra = " (force chains)" if self.contacts else ""
        self.ax.set_title(f"{rf.name}: t = {rf.time[f]:.6g} s, frame {f} of {rf.frames - 1}{extra}")
        return (*self.blocks, self.chains, self.cracked)

    def close(self):
        _mpl().close(self.fig)


def energy_figure(rf, size=(1200, 900)):
    """Energy terms against time, and the balance error on a log scale below them."""
    plt = _mpl()
    e = rf.energy()
    if not e:
        raise CaseError(rf.path, "output.energies", "holds no energies ([output] energies = false)")
    fig, (top, low) = plt.subplots(2, 1, sharex=True, figsize=(size[0] / 100.0, size[1] / 100.0), dpi=100,
                                   gridspec_kw={"height_ratios": [2, 1]})
    t = e["time"]
    labels = {"kinetic": "kinetic", "spring": "spring", "external_work": "work of loads",
              "damping_work": "damping", "boundary_work": "work of supports", "friction_work": "friction and dashpots",
              "fracture_work": "fracture", "step_work": "changes of dt"}
    for k, lab in labels.items():
        if k in e and np.any(e[k] != 0.0):
            top.plot(t, e[k], label=lab)
    top.set_ylabel("energy [J]")
    top.legend(fontsize=8)
    top.grid(alpha=0.3)
    top.set_title(f"{rf.name}: energies (work done is negative where energy leaves)")
    scale = np.maximum.accumulate(np.max(np.abs(np.stack(energy_terms(e))), axis=0))
    rel = np.abs(e["balance_error"]) / np.where(scale > 0, scale, 1.0)
    low.semilogy(t, np.maximum(rel, 1e-17), color="C3")
    low.set_ylabel("|balance error| / largest energy")
    low.set_xlabel("time [s]")
    low.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return fig


def save_figure(fig, path):
    """Write the figure as a whole: a temporary file, then one rename."""
    path = Path(path)
    tmp = path.with_name(path.name + ".part" + path.suffix)
    fig.savefig(tmp, dpi=100, format=path.suffix.lstrip(".") or "png")
    os.replace(tmp, path)


def animate(picture, frames, path, fps=10):
    """The picture over the given frames into a GIF (Pillow) or MP4 (ffmpeg), with a progress bar
    on a terminal."""
    from matplotlib import animation
    path = Path(path)
    if path.suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise CaseError("command line", "--animate", "an .mp4 needs ffmpeg on PATH; give a .gif instead")
        writer = animation.FFMpegWriter(fps=fps)
    elif path.suffix == ".gif":
        writer = animation.PillowWriter(fps=fps)
    else:
        raise CaseError("command line", "--animate", f"must name a .gif or .mp4 file, got {path.name}")
    bar = None
    if sys.stderr.isatty():
        from tqdm import tqdm
        bar = tqdm(total=len(frames), unit="frame", leave=False, file=sys.stderr)
    anim = animation.FuncAnimation(picture.fig, picture.draw, frames=list(frames), blit=False)
    tmp = path.with_name(path.name + ".part" + path.suffix)
    anim.save(tmp, writer=writer, dpi=100,
              progress_callback=(lambda i, n: bar.update(1)) if bar is not None else None)
    if bar is not None:
        bar.close()
    os.replace(tmp, path)


def frames_for_animation(rf, every):
    return range(0, rf.frames, max(1, every))


def info_lines(rf):
    """One screen about a result: what ran, how it ended, what it holds."""
    a = rf.attrs
    e = rf.energy()
    lines = [f"case        {rf.name}: {a.get('status', '?')}"]
    steps = a.get("steps", a.get("last_step", "?"))
    bound = float(a.get("dt_bound", float("nan")))
    bound = f"stability bound then {bound:.6g} s" if bound != float("inf") else "no bond or contact bounded it then"
    lines.append(f"steps       {steps} (planned at the set-up's dt: {a.get('steps_planned', '?')}), "
                 f"dt = {a.get('dt', float('nan')):.6g} s from {a.get('dt_source', '?')} at the set-up ({bound})")
    if "dt_min" in a and a["dt_min"] != a["dt_max"]:  # the summary line's range; its bound is the last step's
        lines.append(f"            dt over the run {a['dt_min']:.6g} .. {a['dt_max']:.6g} s ({a.get('dt_changes', '?')} "
                     f"changes, last {a.get('dt_last', float('nan')):.6g} s)")
    lines.append(f"ranks       {a.get('ranks', '?')}")
    if "wall_time" in a:
        lines.append(f"wall time   set-up {a.get('setup_time', float('nan')):.3g} s, time loop {a['wall_time']:.3g} s")
    t = rf.time
    lines.append(f"frames      {rf.frames}" + (f", t = {t[0]:.6g} .. {t[-1]:.6g} s" if rf.frames else ""))
    lines.append(f"blocks      {rf.nblocks} ({', '.join(n for n in rf.material_names if n)}), "
                 f"bonds {len(rf.interface_blocks)}, broken Gauss points {rf.breaks()}")
    if "contacts" in rf.h5 and rf.frames:
        per = np.diff(rf.h5["contacts/offset"][()])
        lines.append(f"contacts    {int(per[-1])} in the last frame, at most {int(per.max())}")
    if e:
        lines.append(f"energy      balance error {energy_error(e):.3g} (largest |error| / largest energy term)")
    if "last_good" in rf.h5:
        g = rf.h5["last_good"]
        lines.append(f"last good   step {int(g.attrs['step'])}, t = {float(g.attrs['time']):.6g} s")
    if "failure" in a:
        lines.append(f"stopped     {a['failure']}")
    return lines


def default_path(result, suffix):
    stem = Path(result).with_suffix("")
    return stem.with_name(f"{stem.name}-{suffix}")


def parse_size(text):
    try:
        w, h = (int(x) for x in text.lower().split("x"))
        if w > 0 and h > 0 and w * h <= 64e6:
            return w, h
    except ValueError:
        pass
    raise CaseError("command line", "--size", f"must be WIDTHxHEIGHT in pixels, e.g. 1200x900, got {text!r}")


def fitting_size(rf, zoom, energy=False, width=1200):
    """(width, height) in pixels that fit the scene's shape (its first and last frames, or the zoom)."""
    if energy or rf.frames == 0:
        return width, 900
    if zoom is not None:
        dx, dy = zoom[2] - zoom[0], zoom[3] - zoom[1]
    else:
        lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
        for f in (0, rf.frames - 1):
            v = rf.frame("vertices", f)
            if v is None:
                return width, 900
            lo, hi = np.minimum(lo, v.min(axis=0)), np.maximum(hi, v.max(axis=0))
        dx, dy = hi - lo
    aspect = dy / dx if dx > 0 else 1.0
    return width, int(min(max(0.9 * width * aspect + 160, 300), 1600))


def image_target(path, key, overwrite):
    """An image path the user may write: a regular file in an existing folder, replaced only with
    --overwrite (io/paths.check_target, the rule every output follows)."""
    return check_target(path, key, must_be_new=not overwrite, hint=f"give --overwrite to replace it, or another {key}")


def check_zoom(z):
    if z is None:
        return None
    if not all(math.isfinite(v) for v in z) or z[2] <= z[0] or z[3] <= z[1]:
        raise CaseError("command line", "--zoom", f"needs finite X0 Y0 X1 Y1 with X1 > X0 and Y1 > Y0, got {z}")
    return z

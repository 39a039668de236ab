"""Assembly: the interface forces of bonds and contacts summed per block, in global order.

    P~_i = P_i - sum over the interfaces s of block i of oint_s N^T lambda dGamma
(the paper's element force vector). Each interaction writes its force on its two blocks into
its own rows of a contribution array; the sum runs over each block's rows sorted by global
interaction id, so it is the same whatever the rank count (bitwise identical MPI results).
"""

from numba import njit

from .stage import Stage


@njit(cache=True)
def assemble_forces(f, contrib, ptr, slot):
    """f_i += sum of the interface contributions of block i, in global bond order (ptr/slot
    are sorted by global bond id), so the sum is the same whatever the rank count."""
    for i in range(ptr.size - 1):
        fx = f[0, i]
        fy = f[1, i]
        m = f[2, i]
        for k in range(ptr[i], ptr[i + 1]):
            s = slot[k]
            fx += contrib[s, 0]
            fy += contrib[s, 1]
            m += contrib[s, 2]
        f[0, i] = fx
        f[1, i] = fy
        f[2, i] = m
        for r in range(3, f.shape[0]):  # strain forces of linear elements
            e = f[r, i]
            for k in range(ptr[i], ptr[i + 1]):
                e += contrib[slot[k], r]
            f[r, i] = e


class AssemblyStage(Stage):
    name = "assembly"

    def __init__(self, dom, sources, reset=False):
        self.dom = dom
        self.sources = sources  # objects with contrib, csr_ptr, csr_slot: bonds first, then contacts
        self.reset = reset      # no external stage wrote f this step

    def describe(self):
        what = " and ".join(getattr(s, "assembly_name", "interface") for s in self.sources)
        return f"assembly: sum {what} forces per block in global order"

    def __call__(self, ctx):
        f = self.dom.f
        if self.reset:
            f.fill(0.0)
        for src in self.sources:
            assemble_forces(f, src.contrib, src.csr_ptr, src.csr_slot)

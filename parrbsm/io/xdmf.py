"""The XDMF file beside a run's master HDF5 file: what ParaView opens to see the blocks over time
(polygons of the current vertices per frame, with block id, rotation, velocity, the block's
average stress and principal stresses, and, in fracture scenes, the damage of the block's most
damaged interface per cell)."""


def _slab(h5name, dataset, frame, frames, shape, comp=None):
    """XDMF hyperslab picking one frame (and optionally one trailing component) of a dataset."""
    full = (frames,) + tuple(shape)
    nd = len(full)
    start = [frame] + [0] * (nd - 1)
    count = [1] + list(shape)
    if comp is not None:
        start[-1], count[-1] = comp, 1
    out = count[1:-1] if comp is not None else count[1:]
    return (f'<DataItem ItemType="HyperSlab" Type="HyperSlab" Dimensions="{" ".join(map(str, out))}">'
            f'<DataItem Dimensions="3 {nd}" Format="XML">{" ".join(map(str, start))} '
            f'{" ".join(["1"] * nd)} {" ".join(map(str, count))}</DataItem>'
            f'<DataItem Dimensions="{" ".join(map(str, full))}" NumberType="Float" '
            f'Precision="8" Format="HDF">{h5name}:/frames/{dataset}</DataItem></DataItem>')


def xdmf_text(h5name, model, times, settings, damage=False, stress=False):
    """damage: the master has /frames/block_damage (a cell field "damage" per frame); stress: it
    has /frames/block_stress and principal_stress (cell fields sigma_xx, sigma_yy, tau_xy,
    sigma_1, sigma_2)."""
    nb, nv = model.n_global, model.nvertices_global
    nconn = nv + 2 * nb
    frames = len(times)
    grids = []
    for i, t in enumerate(times):
        attrs = []
        if settings["blocks"]:
            attrs.append(f'<Attribute Name="rotation" Center="Cell">'
                         f'{_slab(h5name, "rotation", i, frames, (nb,))}</Attribute>')
            for c, name in enumerate(("vx", "vy", "omega")):
                attrs.append(f'<Attribute Name="{name}" Center="Cell">'
                             f'{_slab(h5name, "velocity", i, frames, (nb, 3), comp=c)}</Attribute>')
        if damage:
            attrs.append(f'<Attribute Name="damage" Center="Cell">'
                         f'{_slab(h5name, "block_damage", i, frames, (nb,))}</Attribute>')
        if stress:
            for c, name in enumerate(("sigma_xx", "sigma_yy", "tau_xy")):
                attrs.append(f'<Attribute Name="{name}" Center="Cell">'
                             f'{_slab(h5name, "block_stress", i, frames, (nb, 3), comp=c)}</Attribute>')
            for c, name in enumerate(("sigma_1", "sigma_2")):
                attrs.append(f'<Attribute Name="{name}" Center="Cell">'
                             f'{_slab(h5name, "principal_stress", i, frames, (nb, 2), comp=c)}</Attribute>')
            if model.element is not None:
                for c, name in enumerate(("element_sigma_xx", "element_sigma_yy", "element_tau_xy")):
                    attrs.append(f'<Attribute Name="{name}" Center="Cell">'
                                 f'{_slab(h5name, "element_stress", i, frames, (nb, 3), comp=c)}</Attribute>')
        if model.element is not None and settings["blocks"]:
            for c, name in enumerate(("eps_xx", "eps_yy", "gamma_xy")):
                attrs.append(f'<Attribute Name="{name}" Center="Cell">'
                             f'{_slab(h5name, "strain", i, frames, (nb, 3), comp=c)}</Attribute>')
        grids.append(
            f'<Grid Name="frame{i}" GridType="Uniform"><Time Value="{float(t)!r}"/>'
            f'<Topology TopologyType="Mixed" NumberOfElements="{nb}">'
            f'<DataItem Dimensions="{nconn}" NumberType="Int" Precision="8" Format="HDF">'
            f'{h5name}:/mesh/connectivity</DataItem></Topology>'
            f'<Geometry GeometryType="XY">{_slab(h5name, "vertices", i, frames, (nv, 2))}</Geometry>'
            f'<Attribute Name="block" Center="Cell"><DataItem Dimensions="{nb}" NumberType="Int" Precision="8" '
            f'Format="HDF">{h5name}:/blocks/id</DataItem></Attribute>'
            + "".join(attrs) + "</Grid>")
    return ('<?xml version="1.0" ?>\n<Xdmf Version="3.0"><Domain>'
            '<Grid Name="blocks" GridType="Collection" CollectionType="Temporal">\n'
            + "\n".join(grids) + "\n</Grid></Domain></Xdmf>\n")

"""The paper's bridge (Zhang et al. (2021), Table 3 and Fig. 3) as an OpenSeesPy model.

Five simply supported spans of 31.5 m (0.55 m overhangs, 0.1 m gaps) on four piers of 15 m,
4 m across, fixed at their base. A span is 16 elastic beam elements with consistent mass; its
section is the one the built-in model calibrates to the paper's span frequencies (7 Hz vertical,
15 Hz torsional, 25 Hz lateral on its bearings). Bearings: vertical, lateral and torsion tied
at both bearings of a span, longitudinal at the first, bending rotations free; on a pier, the
bearing is tied to the pier top through a stiff massless link (the built-in model's rigid
link). Units SI.

Run by ``pemvbi bridge from-opensees docs/examples/opensees_paper_bridge.py --out DIR``, which
reads the modes along ``DECK_NODES`` (one list of node tags per girder, in order along the
track) with the bearings ``BEARINGS`` (x of the two bearings of each span), both defined below.
"""

import math

import openseespy.opensees as ops

N_SPANS, SPAN, OVERHANG, GAP = 5, 31.5, 0.55, 0.10
ELEMENTS_PER_SPAN, ELEMENTS_PER_PIER = 16, 6
PITCH = SPAN + 2 * OVERHANG + GAP
# the span section (calibrated by pem.bridge_calibration on the assembled model)
EI_VERTICAL, EI_LATERAL, GJ, EA = 8.784763012019471e11, 1.0475159938338928e13, 8.409505832841455e11, 3.2e11
MASS, TORSIONAL_MASS = 42000.0, 6.0e5              # kg/m, kg m^2/m
# piers: solid circles of C-concrete
PIER_HEIGHT, PIER_D, PIER_E, PIER_NU, PIER_RHO = 15.0, 4.0, 35.5e9, 0.2, 2500.0

ops.wipe()
ops.model("basic", "-ndm", 3, "-ndf", 6)
ops.geomTransf("Linear", 1, 0.0, 0.0, 1.0)   # girders along x: local z = global z
ops.geomTransf("Linear", 2, 1.0, 0.0, 0.0)   # piers along z

# girders: A = 1 m^2, so that the consistent torsional mass MASS * J / A is TORSIONAL_MASS
A, J = 1.0, TORSIONAL_MASS / MASS
E, G = EA / A, GJ / J
DECK_NODES, BEARINGS, bearing_nodes = [], [], []
tag = 0
for k in range(N_SPANS):
    x0 = k * PITCH
    n_mid = ELEMENTS_PER_SPAN - 2
    xs = [x0] + [x0 + OVERHANG + SPAN * i / n_mid for i in range(n_mid + 1)] + [x0 + SPAN + 2 * OVERHANG]
    nodes = []
    for x in xs:
        tag += 1
        ops.node(tag, x, 0.0, 0.0)
        nodes.append(tag)
    for a, b in zip(nodes[:-1], nodes[1:]):
        ops.element("elasticBeamColumn", a, a, b, A, E, G, J, EI_VERTICAL / E, EI_LATERAL / E, 1,
                    "-mass", MASS, "-cMass")
    DECK_NODES.append(nodes)
    BEARINGS.append((x0 + OVERHANG, x0 + OVERHANG + SPAN))
    bearing_nodes.append((nodes[1], nodes[-2]))

# piers
Ap, Ip, Jp = math.pi * PIER_D**2 / 4, math.pi * PIER_D**4 / 64, math.pi * PIER_D**4 / 32
Gp = PIER_E / (2 * (1 + PIER_NU))
element = 1000
pier_tops = []
for k in range(N_SPANS - 1):
    xp = k * PITCH + SPAN + 2 * OVERHANG + GAP / 2
    column = []
    for i in range(ELEMENTS_PER_PIER + 1):
        tag += 1
        ops.node(tag, xp, 0.0, -PIER_HEIGHT + PIER_HEIGHT * i / ELEMENTS_PER_PIER)
        column.append(tag)
    ops.fix(column[0], 1, 1, 1, 1, 1, 1)
    for a, b in zip(column[:-1], column[1:]):
        element += 1
        ops.element("elasticBeamColumn", element, a, b, Ap, PIER_E, Gp, Jp, Ip, Ip, 2,
                    "-mass", PIER_RHO * Ap, "-cMass")
    pier_tops.append(column[-1])

# bearings
STIFF = 1e4   # the link against the pier: rigid to 1e-5 in the frequencies, yet well conditioned
for k, (first, second) in enumerate(bearing_nodes):
    for side, node in ((0, first), (1, second)):
        dofs = [1, 2, 3, 4] if side == 0 else [2, 3, 4]
        pier = k - 1 if side == 0 else k
        if pier < 0 or pier >= N_SPANS - 1:      # on an abutment
            ops.fix(node, *[1 if d in dofs else 0 for d in range(1, 7)])
            continue
        top = pier_tops[pier]
        tag += 1
        ops.node(tag, ops.nodeCoord(node)[0], 0.0, 0.0)
        element += 1
        ops.element("elasticBeamColumn", element, top, tag, STIFF * Ap, PIER_E, Gp, STIFF * Jp, STIFF * Ip,
                    STIFF * Ip, 1)
        ops.equalDOF(tag, node, *dofs)

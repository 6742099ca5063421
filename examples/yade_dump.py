# A YADE run written as the two dump series granmech analyze-dem reads (docs/dem.md).
#
#     yade -n -x examples/yade_dump.py PACKING.spheres OUTDIR [FRAMES=10] [STRAIN=0.005] [RATE=5]
#
# YADE 2023.02a (Debian's "yade" package).  PACKING.spheres is a periodic packing written
# by YADE's SpherePack.save ("##PERIODIC:: lx ly lz", then "x y z r" per line), e.g.
# ../shared/data/yade_N100_13digits.spheres.  The run: Hertz-Mindlin spheres
# (Ip2_FrictMat_FrictMat_MindlinPhys: G = 29 GPa, nu = 0.2, friction 15 deg), brought to an
# isotropic 69 kPa by PeriTriaxController, then a drained triaxial test: x and y stresses
# held at 69 kPa, z shortened at a true strain RATE (1/s), FRAMES frames STRAIN apart.
#
# What it writes in OUTDIR, in LAMMPS's formats (SI units, compression positive):
#   run.dump       dump custom: id type x y z radius rotx roty rotz -- the cell as a
#                  general triclinic box ("ITEM: BOX BOUNDS abc origin pp pp pp"), the
#                  rotation vector so far (YADE's State.rot(), rad)
#   contacts.dump  dump local: id1 id2 fnx fny fnz ftx fty ftz dx dy dz -- the force on id1
#                  (YADE applies -(normalForce + shearForce) to id1), split into its normal
#                  and tangential parts, and the separation x1 - x2 across the periodic cell
#   pressure.txt   step pxx pyy pzz pxy pxz pyz: YADE's own Love-Weber stress
#                  (utils.getStress(), negated: compression positive; transposed, since
#                  YADE sums force (x) branch and LAMMPS branch (x) force), for --pressure
# Then: granmech analyze-dem OUTDIR/run.dump --contacts OUTDIR/contacts.dump
#           --pressure OUTDIR/pressure.txt --shear-modulus 29e9 --poisson-ratio 0.2
#           --friction-angle 15 --out OUTDIR/analysis
#
# The two dump functions (write_particles, write_contacts) are what a YADE user adds to
# their own script: call them every so many steps (a PyRunner), or at the states to
# analyse, as here.  Each frame is written at a step's end, where the forces of the
# contacts are those YADE summed into getStress() for that state.
import math
import os
import sys

from yade import *  # noqa: F401,F403 -- O, the engines and materials
from yade import utils

SPHERES, OUT = sys.argv[1], sys.argv[2]
FRAMES = int(sys.argv[3]) if len(sys.argv) > 3 else 10
STRAIN = float(sys.argv[4]) if len(sys.argv) > 4 else 0.005
RATE = float(sys.argv[5]) if len(sys.argv) > 5 else 5.0
G, NU, PHI, RHO, P0 = 29e9, 0.2, math.radians(15.0), 2500.0, 69e3
FMT = "%.17g"


def write_particles(fh):
    """One frame of a LAMMPS dump custom file: every sphere, its rotation vector so far."""
    h = O.cell.hSize  # (the cell's edge vectors as columns)
    fh.write("ITEM: TIMESTEP\n%d\nITEM: NUMBER OF ATOMS\n%d\nITEM: BOX BOUNDS abc origin pp pp pp\n"
             % (O.iter, len(O.bodies)))
    for k in range(3):
        fh.write(" ".join(FMT % v for v in (h[0, k], h[1, k], h[2, k], 0.0)) + "\n")
    fh.write("ITEM: ATOMS id type x y z radius rotx roty rotz\n")
    for b in O.bodies:
        x, rot = O.cell.wrap(b.state.pos), b.state.rot()
        fh.write("%d 1 " % (b.id + 1) + " ".join(FMT % v for v in (x[0], x[1], x[2], b.shape.radius,
                                                                  rot[0], rot[1], rot[2])) + "\n")


def write_contacts(fh):
    """One frame of a LAMMPS dump local file: every contact with a force."""
    h = O.cell.hSize
    rows = []
    for i in O.interactions:
        if not i.isReal or i.phys.normalForce.squaredNorm() == 0:
            continue
        p1, p2 = O.bodies[i.id1].state.pos, O.bodies[i.id2].state.pos
        sep = p1 - (p2 + h * i.cellDist)  # (x1 - x2 at the periodic image YADE uses)
        fn, ft = -i.phys.normalForce, -i.phys.shearForce  # (the force on id1)
        rows.append("%d %d " % (i.id1 + 1, i.id2 + 1) + " ".join(FMT % v for v in (
            fn[0], fn[1], fn[2], ft[0], ft[1], ft[2], sep[0], sep[1], sep[2])))
    fh.write("ITEM: TIMESTEP\n%d\nITEM: NUMBER OF ENTRIES\n%d\nITEM: BOX BOUNDS abc origin pp pp pp\n"
             % (O.iter, len(rows)))
    for k in range(3):
        fh.write(" ".join(FMT % v for v in (h[0, k], h[1, k], h[2, k], 0.0)) + "\n")
    fh.write("ITEM: ENTRIES id1 id2 fnx fny fnz ftx fty ftz dx dy dz\n" + "".join(r + "\n" for r in rows))


def write_pressure(fh):
    """YADE's stress, in LAMMPS's convention: getStress() sums f (x) l (force first), LAMMPS's
    pair virial l (x) f (separation first), so its shear components are the transpose's."""
    s = utils.getStress()
    fh.write("%d " % O.iter + " ".join(FMT % -v for v in (s[0, 0], s[1, 1], s[2, 2], s[1, 0], s[2, 0], s[2, 1]))
             + "\n")


def stress_reached(goal, tol=1e-3):
    s = utils.getStress()
    return all(abs(-s[k, k] - goal) <= tol * goal for k in range(3))


sp = pack.SpherePack()
sp.load(SPHERES)
O.periodic = True
O.cell.setBox(sp.cellSize)
O.materials.append(FrictMat(young=2 * G * (1 + NU), poisson=NU, frictionAngle=PHI, density=RHO))
sp.toSimulation()
common = [ForceResetter(), InsertionSortCollider([Bo1_Sphere_Aabb()]),
          InteractionLoop([Ig2_Sphere_Sphere_ScGeom()], [Ip2_FrictMat_FrictMat_MindlinPhys()],
                          [Law2_ScGeom_MindlinPhys_Mindlin()]),
          GlobalStiffnessTimeStepper(timestepSafetyCoefficient=0.8, timeStepUpdateInterval=10)]
O.engines = common + [PeriTriaxController(label="triax", goal=(-P0, -P0, -P0), stressMask=7, globUpdate=1,
                                          maxStrainRate=(1.0, 1.0, 1.0), maxUnbalanced=1e-5, relStressTol=1e-4),
                      NewtonIntegrator(damping=0.2)]
while not (stress_reached(P0) and utils.unbalancedForce() < 1e-4):
    O.run(200, True)
print("isotropic: %d steps, stress %s, unbalanced %.2e" % (O.iter, -utils.getStress().diagonal(),
                                                           utils.unbalancedForce()), flush=True)
O.engines = common + [PeriTriaxController(label="triax", goal=(-P0, -P0, math.log(1 - FRAMES * STRAIN) - 1e-3),
                                          stressMask=3, globUpdate=1, maxStrainRate=(5 * RATE, 5 * RATE, RATE)),
                      NewtonIntegrator(damping=0.2)]
os.makedirs(OUT, exist_ok=True)
z0 = O.cell.hSize[2, 2]
with open(os.path.join(OUT, "run.dump"), "w") as fp, open(os.path.join(OUT, "contacts.dump"), "w") as fc, \
        open(os.path.join(OUT, "pressure.txt"), "w") as fs:
    fs.write("step pxx pyy pzz pxy pxz pyz (Pa, YADE's utils.getStress(), compression positive)\n")
    for frame in range(FRAMES + 1):
        while 1.0 - O.cell.hSize[2, 2] / z0 < frame * STRAIN:
            O.step()
        write_particles(fp)
        write_contacts(fc)
        write_pressure(fs)
        print("frame %d: step %d, axial strain %.4f" % (frame, O.iter, 1.0 - O.cell.hSize[2, 2] / z0), flush=True)

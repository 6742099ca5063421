"""A corpus of bad and unusual command lines, run in-process through ``granmech.cli.main``.

Every bad one must end with exit status 2 (or the documented code), exactly one line on
stderr starting ``granmech: error:`` (argparse's errors included: the parser prints them
in the same form) and no traceback.  The unusual-but-valid ones must work and give the
right number.  The inputs are tiny files written once per module; nothing generates a
packing except two small valid ``pack`` cases.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest

from conftest import cli_result

DATA = Path(__file__).resolve().parents[1] / "data" / "yade"
YADE = str(DATA / "yade_N100_13digits.spheres")

#: two spheres of 1 mm in a 10 mm periodic cube, one contact (0.02 mm overlap)
OK = "##PERIODIC:: 0.01 0.01 0.01\n0.002 0.002 0.002 0.001\n0.00398 0.002 0.002 0.001\n"
#: the same with CRLF line ends, comments, blank lines and a trailing clumpId column
OK_UNUSUAL = ("# written by hand\r\n##PERIODIC:: 0.01 0.01 0.01\r\n# x y z r clumpId\r\n"
              "0.002 0.002 0.002 0.001 -1\r\n\r\n0.00398 0.002 0.002 0.001 -1\r\n")
#: disks: two touching disks in a periodic square
OK_2D = "##PERIODIC:: 0.01 0.01\n0.002 0.002 0.001\n0.00398 0.002 0.001\n"
#: spheres of 2 mm in a 1 mm periodic cube: each touches its own image
SMALL_CELL = "##PERIODIC:: 0.001 0.001 0.001\n0.0005 0.0005 0.0005 0.001\n0.0002 0.0005 0.0005 0.001\n"
#: spheres of 2 mm in a 4.02 mm cube: enough for the default contact tolerance, not for 1e-2
TIGHT_CELL = "##PERIODIC:: 0.00402 0.00402 0.00402\n0.001 0.001 0.001 0.001\n0.00299 0.001 0.001 0.001\n"
BONDED = ["--law", "bonded", "--kn", "1.75e6", "--ks", "8.8e5"]
HM = ["--shear-modulus", "29e9", "--poisson-ratio", "0.2", "--friction-angle", "15"]


def _npz(path, **arrays):
    base = dict(format=np.array("granmech-packing"), version=np.array(1),
                positions=np.array([[0.002, 0.002, 0.002], [0.00398, 0.002, 0.002]]),
                radii=np.array([0.001, 0.001]), cell=np.eye(3) * 0.01, origin=np.zeros(3),
                periodic=np.array(True), metadata=np.array("{}"))
    base.update(arrays)
    for key in [k for k, v in base.items() if v is None]:
        del base[key]
    np.savez(path, **base)


def _contacts(c=1, **over):
    arrays = dict(contact_i=np.zeros(c, int), contact_j=np.ones(c, int), contact_shift=np.zeros((c, 3), int),
                  normal_force=np.ones(c), tangential_force=np.zeros((c, 3)), sliding=np.zeros(c, bool),
                  lost=np.zeros(c, bool))
    arrays.update(over)
    return arrays


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Name -> path of every input file of the corpus."""
    d = tmp_path_factory.mktemp("corpus")
    f = {}

    def text(name, content):
        (d / name).write_text(content, encoding="utf-8", newline="")
        f[name] = str(d / name)

    def raw(name, content: bytes):
        (d / name).write_bytes(content)
        f[name] = str(d / name)

    text("ok.spheres", OK)
    text("ok_unusual.spheres", OK_UNUSUAL)
    text("ok2d.spheres", OK_2D)
    raw("bom.spheres", b"\xef\xbb\xbf" + OK.encode())
    text("garbled.spheres", "##PERIODIC:: 1 1 1\n0.1 0.2 zero 0.1\n")
    text("nan.spheres", "##PERIODIC:: 1 1 1\n0.1 nan 0.2 0.1\n0.5 0.5 0.5 0.1\n")
    text("inf.spheres", "##PERIODIC:: 1 1 1\n0.1 inf 0.2 0.1\n0.5 0.5 0.5 0.1\n")
    text("huge.spheres", "##PERIODIC:: 1 1 1\n0.1 1e999 0.2 0.1\n")
    text("negr.spheres", "##PERIODIC:: 1 1 1\n0.1 0.1 0.1 -0.1\n0.5 0.5 0.5 0.1\n")
    text("zeror.spheres", "##PERIODIC:: 1 1 1\n0.1 0.1 0.1 0\n")
    text("negr_box.txt", "0.1 0.1 0.1 -0.1\n0.5 0.5 0.5 0.1\n")
    text("empty.spheres", "")
    text("comments.spheres", "# nothing\n# at all\n")
    text("header_only.spheres", "##PERIODIC:: 1 1 1\n")
    text("columns.spheres", "0 0 0 1\n1 1 1\n")
    text("one_col.spheres", "0.5\n0.7\n")
    text("six_cols.spheres", "1 2 3 4 5 6\n")
    text("header_1len.spheres", "##PERIODIC:: 1\n0.1 0.1 0.1\n")
    text("header_4len.spheres", "##PERIODIC:: 1 1 1 1\n0.1 0.1 0.1 0.1\n")
    text("header_neg.spheres", "##PERIODIC:: 1 -1 1\n0.1 0.1 0.1 0.1\n")
    text("header_zero.spheres", "##PERIODIC:: 1 0 1\n0.1 0.1 0.1 0.1\n")
    text("header_garbage.spheres", "##PERIODIC:: a b c\n0.1 0.1 0.1 0.1\n")
    text("header_2d_cols3d.spheres", "##PERIODIC:: 1 1\n0.1 0.1 0.1 0.1 0.1\n")
    text("header_3d_cols2d.spheres", "##PERIODIC:: 1 1 1\n0.1 0.1 0.1\n")
    text("garbage.spheres", "hello world\nthis is not a packing\n")
    text("html.txt", "<html><body>404 not found</body></html>\n")
    text("big_radius.spheres", "##PERIODIC:: 0.01 0.01 0.01\n0.005 0.005 0.005 0.02\n0.001 0.001 0.001 0.001\n")
    text("far.spheres", "##PERIODIC:: 0.01 0.01 0.01\n0.001 0.001 0.001 0.001\n0.005 0.005 0.005 0.001\n")
    text("overlap.spheres", "##PERIODIC:: 0.01 0.01 0.01\n0.002 0.002 0.002 0.001\n0.0038 0.002 0.002 0.001\n")
    text("single.spheres", "##PERIODIC:: 0.01 0.01 0.01\n0.005 0.005 0.005 0.001\n")
    text("small_cell.spheres", SMALL_CELL)
    text("tight_cell.spheres", TIGHT_CELL)
    text("ok.xyz", OK)
    text("noext", OK)
    raw("binary.spheres", b"\x00\xff\xfe\x89PNG\r\n\x1a\n")
    raw("latin1.spheres", "##PERIODIC:: 1 1 1\n0,1 0,1 0,1 0,1 \xe9\n".encode("latin-1"))
    raw("nul.txt", b"0.1 0.1\x00 0.1\n")
    os.mkdir(d / "dir.spheres")
    f["dir.spheres"] = str(d / "dir.spheres")
    os.mkdir(d / "dir.npz")
    f["dir.npz"] = str(d / "dir.npz")
    # .npz archives
    rng = np.random.default_rng(0)
    raw("random.npz", rng.bytes(300))
    raw("empty.npz", b"")
    raw("text.npz", b"this is text, not a zip archive\n")
    _npz(d / "good.npz")
    f["good.npz"] = str(d / "good.npz")
    raw("truncated.npz", (d / "good.npz").read_bytes()[:200])
    raw("truncated_half.npz", (d / "good.npz").read_bytes()[: len((d / "good.npz").read_bytes()) // 2])
    buf = io.BytesIO()
    np.save(buf, np.zeros(3))
    raw("npy_renamed.npz", buf.getvalue())
    with zipfile.ZipFile(d / "empty_zip.npz", "w"):
        pass
    f["empty_zip.npz"] = str(d / "empty_zip.npz")
    with zipfile.ZipFile(d / "zip_junk.npz", "w") as z:
        z.writestr("positions.npy", b"not an npy member")
    f["zip_junk.npz"] = str(d / "zip_junk.npz")
    np.savez(d / "other.npz", positions=np.zeros((2, 3)))
    f["other.npz"] = str(d / "other.npz")
    npz_cases = {
        "object.npz": dict(positions=np.array([object(), object()], dtype=object)),
        "object_meta.npz": dict(metadata=np.array({"law": 1}, dtype=object)),
        "pos1d.npz": dict(positions=np.array([0.1, 0.2, 0.3])),
        "pos4d.npz": dict(positions=np.zeros((2, 4))),
        "pos_str.npz": dict(positions=np.array([["a", "b", "c"], ["d", "e", "f"]])),
        "pos_complex.npz": dict(positions=np.zeros((2, 3), complex)),
        "pos_nan.npz": dict(positions=np.array([[np.nan, 0, 0], [0.004, 0.002, 0.002]])),
        "radii_neg.npz": dict(radii=np.array([0.001, -0.001])),
        "radii_len.npz": dict(radii=np.array([0.001, 0.001, 0.001])),
        "radii_2d.npz": dict(radii=np.ones((2, 2)) * 0.001),
        "cell_singular.npz": dict(cell=np.zeros((3, 3))),
        "cell_rank2.npz": dict(cell=np.array([[0.01, 0.01, 0], [0, 0, 0.01], [0, 0, 0]])),
        "cell_shape.npz": dict(cell=np.eye(2) * 0.01),
        "cell_inf.npz": dict(cell=np.diag(np.full(3, np.inf))),
        "origin_shape.npz": dict(origin=np.zeros(5)),
        "periodic_array.npz": dict(periodic=np.array([True, False])),
        "no_format.npz": dict(format=None),
        "format_int.npz": dict(format=np.array(7)),
        "no_radii.npz": dict(radii=None),
        "version_99.npz": dict(version=np.array(99)),
        "version_str.npz": dict(version=np.array("one")),
        "meta_list.npz": dict(metadata=np.array("[1, 2]")),
        "meta_bad_json.npz": dict(metadata=np.array("{law: bonded")),
        "meta_law_str.npz": dict(metadata=np.array('{"law": "bonded"}')),
        "meta_law_unknown.npz": dict(metadata=np.array('{"law": {"name": "plastic", "parameters": {}}}')),
        "meta_law_params_str.npz": dict(metadata=np.array(
            '{"law": {"name": "bonded", "parameters": {"kn": "stiff", "ks": 1}}}')),
        "meta_array.npz": dict(metadata=np.array(["{}", "{}"])),
        "forces_len.npz": _contacts(1, normal_force=np.ones(3)),
        "tangential_shape.npz": _contacts(1, tangential_force=np.zeros((1, 2))),
        "contact_j_len.npz": _contacts(2, contact_j=np.ones(1, int)),
        "contact_missing.npz": {k: v for k, v in _contacts(1).items() if k != "contact_j"},
        "contact_index.npz": _contacts(1, contact_j=np.array([7])),
        "contact_float_index.npz": _contacts(1, contact_i=np.array([0.5])),
        "forces_nan.npz": _contacts(1, normal_force=np.array([np.nan])),
        "sliding_int.npz": _contacts(1, sliding=np.array([3])),
    }
    for name, arrays in npz_cases.items():
        _npz(d / name, **arrays)
        f[name] = str(d / name)
    # an .npz written by granmech with a state that does not match: the reader accepts,
    # the commands fall back to the law's initial state
    _npz(d / "stale_state.npz", **_contacts(1, contact_j=np.array([0]), contact_shift=np.array([[1, 0, 0]])))
    f["stale_state.npz"] = str(d / "stale_state.npz")
    (d / "afile").write_text("x")
    f["afile"] = str(d / "afile")
    f["dir"] = str(d)
    f["missing_dir"] = str(d / "no_such_folder")
    return f


def run_cli(capsys, argv):
    return cli_result(capsys, *argv)


def expand(argv, files):
    """Replace ``@name`` by the path of corpus file ``name``."""
    return [files[a[1:]] if isinstance(a, str) and a.startswith("@") else a for a in argv]


# (id, argv, exit status); "@name" is a file of the corpus
BAD = [
    # top level
    ("no-args", [], 2),
    ("unknown-command", ["frobnicate"], 2),
    ("unknown-option", ["--frobnicate"], 2),
    ("only-option-value", ["-x", "1"], 2),
    ("unknown-pack-option", ["pack", "--preset", "A", "-o", "x.npz", "--colour", "red"], 2),
    ("unknown-info-option", ["info", "@ok.spheres", "--verbose"], 2),
    ("info-no-file", ["info"], 2),
    ("moduli-no-file", ["moduli"], 2),
    ("info-two-files", ["info", "@ok.spheres", "@ok.spheres"], 2),
    ("analyze-no-folder", ["analyze"], 2),
    ("run-no-config", ["run"], 2),
    ("reproduce-no-out", ["reproduce"], 2),
    ("pack-no-output", ["pack", "--preset", "A"], 2),
    ("version-with-junk", ["--version-x"], 2),
    # info: bad files
    ("info-missing", ["info", "/nonexistent/p.spheres"], 2),
    ("info-garbled", ["info", "@garbled.spheres"], 2),
    ("info-nan", ["info", "@nan.spheres"], 2),
    ("info-inf", ["info", "@inf.spheres"], 2),
    ("info-huge", ["info", "@huge.spheres"], 2),
    ("info-negative-radius", ["info", "@negr.spheres"], 2),
    ("info-zero-radius", ["info", "@zeror.spheres"], 2),
    ("info-negative-radius-box", ["info", "@negr_box.txt"], 2),
    ("info-empty", ["info", "@empty.spheres"], 2),
    ("info-comments-only", ["info", "@comments.spheres"], 2),
    ("info-header-only", ["info", "@header_only.spheres"], 2),
    ("info-columns", ["info", "@columns.spheres"], 2),
    ("info-one-column", ["info", "@one_col.spheres"], 2),
    ("info-six-columns", ["info", "@six_cols.spheres"], 2),
    ("info-header-1-length", ["info", "@header_1len.spheres"], 2),
    ("info-header-4-lengths", ["info", "@header_4len.spheres"], 2),
    ("info-header-negative", ["info", "@header_neg.spheres"], 2),
    ("info-header-zero", ["info", "@header_zero.spheres"], 2),
    ("info-header-garbage", ["info", "@header_garbage.spheres"], 2),
    ("info-header-2d-cols-3d", ["info", "@header_2d_cols3d.spheres"], 2),
    ("info-header-3d-cols-2d", ["info", "@header_3d_cols2d.spheres"], 2),
    ("info-garbage-text", ["info", "@garbage.spheres"], 2),
    ("info-html", ["info", "@html.txt"], 2),
    ("info-big-radius", ["info", "@big_radius.spheres"], 2),
    ("info-binary", ["info", "@binary.spheres"], 2),
    ("info-latin1", ["info", "@latin1.spheres"], 2),
    ("info-nul", ["info", "@nul.txt"], 2),
    ("info-bad-extension", ["info", "@ok.xyz"], 2),
    ("info-no-extension", ["info", "@noext"], 2),
    ("info-directory", ["info", "@dir.spheres"], 2),
    ("info-directory-npz", ["info", "@dir.npz"], 2),
    ("info-dev-null", ["info", "/dev/null"], 2),
    ("info-negative-tolerance", ["info", "@ok.spheres", "--contact-tolerance", "-1"], 2),
    ("info-nan-tolerance", ["info", "@ok.spheres", "--contact-tolerance", "nan"], 2),
    ("info-text-tolerance", ["info", "@ok.spheres", "--contact-tolerance", "big"], 2),
    ("info-huge-tolerance", ["info", "@ok.spheres", "--contact-tolerance", "10"], 2),
    ("info-tolerance-above-range", ["info", "@ok.spheres", "--contact-tolerance", "0.011"], 2),
    ("moduli-huge-tolerance", ["moduli", "@ok.spheres", *BONDED, "--contact-tolerance", "10"], 2),
    ("info-small-cell", ["info", "@small_cell.spheres"], 2),
    ("moduli-small-cell", ["moduli", "@small_cell.spheres", *BONDED], 2),
    ("info-tight-cell-large-tolerance", ["info", "@tight_cell.spheres", "--contact-tolerance", "0.01"], 2),
    # info: bad .npz
    ("npz-random-bytes", ["info", "@random.npz"], 2),
    ("npz-empty-file", ["info", "@empty.npz"], 2),
    ("npz-text", ["info", "@text.npz"], 2),
    ("npz-truncated", ["info", "@truncated.npz"], 2),
    ("npz-truncated-half", ["info", "@truncated_half.npz"], 2),
    ("npz-is-npy", ["info", "@npy_renamed.npz"], 2),
    ("npz-empty-zip", ["info", "@empty_zip.npz"], 2),
    ("npz-zip-junk", ["info", "@zip_junk.npz"], 2),
    ("npz-not-granmech", ["info", "@other.npz"], 2),
    ("npz-object", ["info", "@object.npz"], 2),
    ("npz-object-metadata", ["info", "@object_meta.npz"], 2),
    ("npz-positions-1d", ["info", "@pos1d.npz"], 2),
    ("npz-positions-4d", ["info", "@pos4d.npz"], 2),
    ("npz-positions-text", ["info", "@pos_str.npz"], 2),
    ("npz-positions-complex", ["info", "@pos_complex.npz"], 2),
    ("npz-positions-nan", ["info", "@pos_nan.npz"], 2),
    ("npz-radii-negative", ["info", "@radii_neg.npz"], 2),
    ("npz-radii-length", ["info", "@radii_len.npz"], 2),
    ("npz-radii-2d", ["info", "@radii_2d.npz"], 2),
    ("npz-cell-singular", ["info", "@cell_singular.npz"], 2),
    ("npz-cell-rank-2", ["info", "@cell_rank2.npz"], 2),
    ("npz-cell-shape", ["info", "@cell_shape.npz"], 2),
    ("npz-cell-inf", ["info", "@cell_inf.npz"], 2),
    ("npz-origin-shape", ["info", "@origin_shape.npz"], 2),
    ("npz-periodic-array", ["info", "@periodic_array.npz"], 2),
    ("npz-no-format", ["info", "@no_format.npz"], 2),
    ("npz-format-int", ["info", "@format_int.npz"], 2),
    ("npz-no-radii", ["info", "@no_radii.npz"], 2),
    ("npz-version-99", ["info", "@version_99.npz"], 2),
    ("npz-version-text", ["info", "@version_str.npz"], 2),
    ("npz-metadata-list", ["info", "@meta_list.npz"], 2),
    ("npz-metadata-bad-json", ["info", "@meta_bad_json.npz"], 2),
    ("npz-metadata-law-text", ["info", "@meta_law_str.npz"], 2),
    ("npz-metadata-array", ["info", "@meta_array.npz"], 2),
    ("npz-forces-length", ["info", "@forces_len.npz"], 2),
    ("npz-tangential-shape", ["info", "@tangential_shape.npz"], 2),
    ("npz-contact-j-length", ["info", "@contact_j_len.npz"], 2),
    ("npz-contact-missing", ["info", "@contact_missing.npz"], 2),
    ("npz-contact-index", ["info", "@contact_index.npz"], 2),
    ("npz-contact-float-index", ["info", "@contact_float_index.npz"], 2),
    ("npz-forces-nan", ["info", "@forces_nan.npz"], 2),
    ("npz-sliding-int", ["info", "@sliding_int.npz"], 2),
    ("moduli-npz-unknown-law", ["moduli", "@meta_law_unknown.npz"], 2),
    ("moduli-npz-law-params-text", ["moduli", "@meta_law_params_str.npz"], 2),
    # moduli: laws and options
    ("moduli-missing", ["moduli", "/nonexistent.spheres", *BONDED], 2),
    ("moduli-no-contacts", ["moduli", "@far.spheres", *BONDED], 2),
    ("moduli-single-particle", ["moduli", "@single.spheres", *BONDED], 2),
    ("moduli-overlap", ["moduli", "@overlap.spheres", *BONDED], 2),
    ("moduli-mechanism", ["moduli", "@ok.spheres", *BONDED], 2),
    ("moduli-negative-kn", ["moduli", YADE, "--law", "bonded", "--kn", "-1.75e6", "--ks", "8.8e5"], 2),
    ("moduli-negative-kn-equals", ["moduli", YADE, "--law", "bonded", "--kn=-1e6", "--ks", "1e5"], 2),
    ("moduli-negative-ks", ["moduli", YADE, "--law", "bonded", "--kn", "1e6", "--ks", "-1"], 2),
    ("moduli-zero-ks", ["moduli", YADE, "--law", "bonded", "--kn", "1e6", "--ks", "0"], 2),
    ("moduli-zero-kn", ["moduli", YADE, "--law", "bonded", "--kn", "0", "--ks", "1"], 2),
    ("moduli-nan-kn", ["moduli", YADE, "--law", "bonded", "--kn", "nan", "--ks", "1e5"], 2),
    ("moduli-inf-kn", ["moduli", YADE, "--law", "bonded", "--kn", "inf", "--ks", "1e5"], 2),
    ("moduli-minus-inf-kn", ["moduli", YADE, "--law", "bonded", "--kn", "-inf", "--ks", "1e5"], 2),
    ("moduli-text-kn", ["moduli", YADE, "--law", "bonded", "--kn", "stiff", "--ks", "1e5"], 2),
    ("moduli-kn-no-value", ["moduli", YADE, "--law", "bonded", "--kn"], 2),
    ("moduli-bonded-missing-ks", ["moduli", YADE, "--law", "bonded", "--kn", "1e6"], 2),
    ("moduli-hm-missing", ["moduli", YADE, "--law", "hertz-mindlin", "--shear-modulus", "29e9"], 2),
    ("moduli-hm-default-missing", ["moduli", YADE], 2),
    ("moduli-friction-95", ["moduli", YADE, "--shear-modulus", "29e9", "--poisson-ratio", "0.2",
                            "--friction-angle", "95"], 2),
    ("moduli-friction-negative", ["moduli", YADE, "--shear-modulus", "29e9", "--poisson-ratio", "0.2",
                                  "--friction-angle", "-5"], 2),
    ("moduli-poisson-half", ["moduli", YADE, "--shear-modulus", "29e9", "--poisson-ratio", "0.5",
                             "--friction-angle", "15"], 2),
    ("moduli-shear-negative", ["moduli", YADE, "--shear-modulus", "-29e9", "--poisson-ratio", "0.2",
                               "--friction-angle", "15"], 2),
    ("moduli-unknown-law", ["moduli", YADE, "--law", "plastic"], 2),
    ("moduli-bonded-with-hm-flag", ["moduli", YADE, *BONDED, "--friction-angle", "15"], 2),
    ("moduli-bonded-with-hm-flags", ["moduli", YADE, *BONDED, "--shear-modulus", "1e9", "--poisson-ratio", "0.2"], 2),
    ("moduli-hm-with-kn", ["moduli", YADE, "--law", "hertz-mindlin", *HM, "--kn", "1e6"], 2),
    ("moduli-default-law-with-ks", ["moduli", YADE, *HM, "--ks", "1e6"], 2),
    ("moduli-torsional-2d", ["moduli", "@ok2d.spheres", *BONDED, "--method", "simulation", "--torsional", "1"], 2),
    ("moduli-rolling-uniform", ["moduli", YADE, *BONDED, "--rolling", "1e-3"], 2),
    ("moduli-torsional-uniform", ["moduli", YADE, *BONDED, "--torsional", "1e-3"], 2),
    ("moduli-geometric-uniform", ["moduli", YADE, *BONDED, "--geometric"], 2),
    ("moduli-rolling-negative", ["moduli", YADE, *BONDED, "--method", "simulation", "--rolling", "-1"], 2),
    ("moduli-rolling-nan", ["moduli", YADE, *BONDED, "--method", "simulation", "--rolling", "nan"], 2),
    ("moduli-bad-method", ["moduli", YADE, *BONDED, "--method", "fast"], 2),
    # pack
    ("pack-proc", ["pack", "--preset", "A", "--quiet", "-o", "/proc/x.npz"], 2),
    ("pack-missing-folder", ["pack", "--preset", "A", "--quiet", "-o", "@missing_dir", "x"], 2),
    ("pack-into-missing-folder", ["pack", "--preset", "A", "--quiet", "-o", "missing_folder_xyz/x.npz"], 2),
    ("pack-to-folder", ["pack", "--preset", "A", "--quiet", "-o", "@dir"], 2),
    ("pack-to-npz-folder", ["pack", "--preset", "A", "--quiet", "-o", "@dir.npz"], 2),
    ("pack-under-a-file", ["pack", "--preset", "A", "--quiet", "-o", "/dev/null/x.npz"], 2),
    ("pack-spheres-output", ["pack", "--preset", "A", "--quiet", "-o", "x.spheres"], 2),
    ("pack-no-extension", ["pack", "--preset", "A", "--quiet", "-o", "packing"], 2),
    ("pack-dev-null", ["pack", "--preset", "A", "--quiet", "-o", "/dev/null"], 2),
    ("pack-empty-output", ["pack", "--preset", "A", "--quiet", "-o", ""], 2),
    ("pack-unknown-option-after", ["pack", "--preset", "A", "-o", "x.npz", "--frob"], 2),
    ("pack-zero-ks", ["pack", "--preset", "A", "--law", "bonded", "--ks", "0", "--quiet", "-o", "x.npz"], 2),
    ("pack-small-fraction-alone", ["pack", "--dim", "2", "--n", "20", "--diameter", "0.01", "--pressure", "1e4",
                                   "--small-fraction", "0.5", *BONDED, "-o", "@dir", "sf.npz"], 2),
    ("pack-preset-a-small-fraction", ["pack", "--preset", "A", "--small-fraction", "0.5", "-o", "x.npz"], 2),
    ("pack-diameter-huge", ["pack", "--preset", "C", "--diameter", "1e300", "-o", "x.npz"], 2),
    ("pack-diameter-tiny", ["pack", "--preset", "C", "--diameter", "1e-300", "-o", "x.npz"], 2),
    ("pack-diameter-11m", ["pack", "--preset", "C", "--diameter", "11", "-o", "x.npz"], 2),
    ("pack-pressure-vs-kn-high", ["pack", "--dim", "2", "--n", "60", "--diameter", "0.01", "--pressure", "1e12",
                                  *BONDED, "--quiet", "-o", "x.npz"], 2),
    ("pack-pressure-vs-kn-low", ["pack", "--dim", "2", "--n", "60", "--diameter", "0.01", "--pressure", "1e-30",
                                 *BONDED, "--quiet", "-o", "x.npz"], 2),
    ("pack-pressure-vs-hertz-high", ["pack", "--preset", "C", "--pressure", "1e12", "--quiet", "-o", "x.npz"], 2),
    ("pack-pressure-vs-hertz-low", ["pack", "--preset", "B", "--pressure", "1", "--quiet", "-o", "x.npz"], 2),
    ("pack-seed-negative", ["pack", "--preset", "A", "--seed=-1", "-o", "x.npz"], 2),
    ("pack-seed-negative-space", ["pack", "--preset", "A", "--seed", "-1", "-o", "x.npz"], 2),
    ("pack-seed-huge", ["pack", "--preset", "A", "--seed", str(2**70), "-o", "x.npz"], 2),
    ("pack-seed-float", ["pack", "--preset", "A", "--seed", "1.5", "-o", "x.npz"], 2),
    ("pack-n-zero", ["pack", "--dim", "2", "--n", "0", "--diameter", "0.01", "--pressure", "1e4", "-o", "x.npz"], 2),
    ("pack-n-negative", ["pack", "--dim", "2", "--n", "-5", "--diameter", "0.01", "--pressure", "1e4", "-o", "x.npz"], 2),
    ("pack-n-one", ["pack", "--dim", "2", "--n", "1", "--diameter", "0.01", "--pressure", "1e4", "-o", "x.npz"], 2),
    ("pack-n-float", ["pack", "--dim", "2", "--n", "10.5", "--diameter", "0.01", "--pressure", "1e4", "-o", "x.npz"], 2),
    ("pack-n-too-few", ["pack", "--preset", "C", "--n", "3", "--quiet", "-o", "@dir", "few.npz"], 2),
    ("pack-diameter-zero", ["pack", "--preset", "A", "--diameter", "0", "-o", "x.npz"], 2),
    ("pack-diameter-negative", ["pack", "--preset", "A", "--diameter", "-1e-3", "-o", "x.npz"], 2),
    ("pack-diameter-inf", ["pack", "--preset", "A", "--diameter", "inf", "-o", "x.npz"], 2),
    ("pack-pressure-negative", ["pack", "--preset", "A", "--pressure", "-1", "-o", "x.npz"], 2),
    ("pack-pressure-nan", ["pack", "--preset", "A", "--pressure", "nan", "-o", "x.npz"], 2),
    ("pack-pressure-zero", ["pack", "--preset", "A", "--pressure", "0", "-o", "x.npz"], 2),
    ("pack-dim-4", ["pack", "--dim", "4", "--n", "10", "--diameter", "0.01", "--pressure", "1e4", "-o", "x.npz"], 2),
    ("pack-dim-1", ["pack", "--dim", "1", "--n", "10", "--diameter", "0.01", "--pressure", "1e4", "-o", "x.npz"], 2),
    ("pack-size-ratio-2", ["pack", "--preset", "B", "--size-ratio", "2", "-o", "x.npz"], 2),
    ("pack-size-ratio-0", ["pack", "--preset", "B", "--size-ratio", "0", "-o", "x.npz"], 2),
    ("pack-size-ratio-alone", ["pack", "--dim", "2", "--n", "20", "--diameter", "0.01", "--pressure", "1e4",
                               "--size-ratio", "0.7", *BONDED, "-o", "@dir", "sr.npz"], 2),
    ("pack-small-fraction-1.5", ["pack", "--preset", "B", "--small-fraction", "1.5", "-o", "x.npz"], 2),
    ("pack-small-fraction-negative", ["pack", "--preset", "B", "--small-fraction", "-0.1", "-o", "x.npz"], 2),
    ("pack-polydispersity-negative", ["pack", "--preset", "C", "--polydispersity", "-1", "-o", "x.npz"], 2),
    ("pack-polydispersity-half", ["pack", "--preset", "C", "--polydispersity", "0.5", "-o", "x.npz"], 2),
    ("pack-polydispersity-inf", ["pack", "--preset", "C", "--polydispersity", "inf", "-o", "x.npz"], 2),
    ("pack-unknown-preset", ["pack", "--preset", "D", "-o", "x.npz"], 2),
    ("pack-incomplete-spec", ["pack", "--dim", "2", "--n", "10", "-o", "@dir", "inc.npz"], 2),
    ("pack-bonded-with-hm-flag", ["pack", "--preset", "A", "--law", "bonded", "--friction-angle", "10",
                                  "-o", "@dir", "bh.npz"], 2),
    ("pack-hm-with-kn", ["pack", "--preset", "A", "--kn", "1e6", "-o", "@dir", "hk.npz"], 2),
    ("pack-negative-kn", ["pack", "--preset", "A", "--law", "bonded", "--kn", "-1.75e6", "-o", "@dir", "nk.npz"], 2),
    ("pack-nan-shear", ["pack", "--preset", "C", "--shear-modulus", "nan", "-o", "@dir", "ns.npz"], 2),
    # demo
    ("demo-to-folder", ["demo", "-o", "@dir"], 2),
    ("demo-proc", ["demo", "-o", "/proc/demo.npz"], 2),
    ("demo-missing-folder", ["demo", "-o", "missing_folder_xyz/demo.npz"], 2),
    ("demo-spheres", ["demo", "-o", "@dir", "demo.spheres"], 2),
    ("demo-seed-negative", ["demo", "--seed", "-3"], 2),
    ("demo-empty-output", ["demo", "-o", ""], 2),
    ("demo-no-extension", ["demo", "-o", "demo"], 2),
    # run
    ("run-directory", ["run", "@dir"], 2),
    ("run-missing", ["run", "/nonexistent/run.toml"], 2),
    ("run-binary", ["run", "@binary.spheres"], 2),
    ("run-random-bytes", ["run", "@random.npz"], 2),
    ("run-nul", ["run", "@nul.txt"], 2),
    ("run-dev-null", ["run", "/dev/null"], 2),
    ("run-resume-and-overwrite", ["run", "@ok.spheres", "--resume", "--overwrite"], 2),
    # analyze
    ("analyze-missing", ["analyze", "/nonexistent/run"], 2),
    ("analyze-file", ["analyze", "@afile"], 2),
    ("analyze-not-a-run", ["analyze", "@dir"], 2),
    # reproduce
    ("reproduce-out-file", ["reproduce", "--out", "@afile", "--quick", "--particles", "16"], 2),
    ("reproduce-out-under-file", ["reproduce", "--out", "/dev/null/out", "--quick"], 2),
    ("reproduce-particles-few", ["reproduce", "--out", "@dir", "--particles", "3"], 2),
    ("reproduce-seed-negative", ["reproduce", "--out", "@dir", "--seed", "-2"], 2),
    ("reproduce-empty-out", ["reproduce", "--out", "", "--quick"], 2),
]


def _join(argv, files):
    """``-o @dir name`` -> ``-o <dir>/name`` (a file in a corpus folder)."""
    argv = expand(argv, files)
    out = []
    k = 0
    while k < len(argv):
        a = argv[k]
        if a in (files["dir"], files["missing_dir"]) and k + 1 < len(argv) and argv[k - 1] == "-o":
            out.append(os.path.join(a, argv[k + 1]))
            k += 2
            continue
        out.append(a)
        k += 1
    return out


def test_the_corpus_is_large():
    assert len(BAD) >= 110
    assert len({case[0] for case in BAD}) == len(BAD)


@pytest.mark.parametrize("argv,code", [pytest.param(a, c, id=i) for i, a, c in BAD])
def test_bad_invocation_is_one_error_line(capsys, files, tmp_path, monkeypatch, argv, code):
    monkeypatch.chdir(tmp_path)  # relative outputs land in a scratch folder
    rc, out, err = run_cli(capsys, _join(argv, files))
    assert rc == code, err
    assert "Traceback" not in err and "Traceback" not in out
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("granmech: error: ")
    # no Python internals in the message
    for word in ("__init__", "allow_pickle", "positional argument", "Errno", "object has no attribute"):
        assert word not in err, err
    assert out == ""
    assert sorted(os.listdir(tmp_path)) == []  # nothing half-written


# ------------------------------------------------------------------ messages that say what and how
@pytest.mark.parametrize("argv,words", [
    (["info", "@object.npz"], ["holds Python objects"]),
    (["info", "@forces_len.npz"], ["normal_force", "shape"]),
    (["info", "@cell_singular.npz"], ["singular"]),
    (["info", "@random.npz"], ["not a granmech .npz packing"]),
    (["moduli", YADE, "--law", "bonded", "--kn", "-1.75e6", "--ks", "1"], ["--kn", "positive", "-1750000"]),
    (["moduli", YADE, "--law", "hertz-mindlin", "--shear-modulus", "29e9"], ["--poisson-ratio (-)",
                                                                             "--friction-angle (degrees)"]),
    (["moduli", YADE, *BONDED, "--friction-angle", "1"], ["--friction-angle", "hertz-mindlin", "do nothing"]),
    (["moduli", YADE, *BONDED, "--rolling", "1"], ["simulation method only", "--method simulation"]),
    (["pack", "--preset", "C", "--n", "3", "--quiet", "-o", "x.npz"], ["--n 3", "at least 16 of these particles"]),
    (["pack", "--preset", "A", "-o", "/proc/x.npz"], ["cannot write /proc/x.npz"]),
    (["pack", "--preset", "A", "--seed=-1", "-o", "x.npz"], ["--seed", "0 to"]),
    (["run", "@dir"], ["folder", "TOML"]),
    (["pack", "--preset", "A", "-o", ""], ["-o needs a file name"]),
    (["reproduce", "--out", ""], ["--out needs a folder name"]),
    (["pack", "--preset", "A", "-o", "xnoext"], ["-o must end in .npz", "xnoext"]),
    (["pack", "--preset", "A", "-o", "/dev/null"], ["-o must end in .npz", "/dev/null"]),
    (["info", "@ok.spheres", "--frob"], ["unrecognized arguments: --frob", "(see: granmech info --help)"]),
    (["moduli", "@ok.spheres", "--frob", "1"], ["(see: granmech moduli --help)"]),
    (["pack", "--preset", "A", "-o", "x.npz", "--frob"], ["(see: granmech pack --help)"]),
    (["moduli", YADE, "--law", "bonded", "--kn", "1e6", "--ks", "0"], ["--ks", "positive", "N/m"]),
    (["pack", "--preset", "A", "--law", "bonded", "--ks", "0", "-o", "x.npz"], ["--ks", "positive", "N/m"]),
    (["pack", "--preset", "A", "--law", "bonded", "--kn", "-1", "-o", "x.npz"], ["--kn", "N/m"]),
    (["pack", "--preset", "A", "--small-fraction", "0.5", "-o", "x.npz"], ["--small-fraction", "--size-ratio"]),
    (["pack", "--preset", "C", "--diameter", "1e300", "-o", "x.npz"], ["--diameter", "[1e-09, 10]"]),
    (["pack", "--dim", "2", "--n", "60", "--diameter", "0.01", "--pressure", "1e12", *BONDED, "-o", "x.npz"],
     ["--pressure 1e+12 Pa", "of their diameter", "kn = 1.75e+06", "lower the pressure or stiffen the contacts"]),
    (["pack", "--dim", "2", "--n", "60", "--diameter", "0.01", "--pressure", "1e-30", *BONDED, "-o", "x.npz"],
     ["--pressure 1e-30 Pa", "round-off", "raise the pressure"]),
    (["pack", "--preset", "C", "--pressure", "1e12", "-o", "x.npz"], ["E* = 3.625e+10 Pa", "lower the pressure"]),
    (["pack", "--preset", "B", "--law", "bonded", "--kn", "1e12", "-o", "x.npz"],
     ["preset B's pressure 1.725e+04 Pa", "soften the contacts"]),
    (["moduli", "@ok.spheres", *BONDED, "--contact-tolerance", "10"], ["--contact-tolerance", "[0, 0.01]"]),
    (["info", "@small_cell.spheres"], ["small_cell.spheres", "too small for its particles", "0.001 m"]),
    (["moduli", "@small_cell.spheres", *BONDED], ["small_cell.spheres", "cell size"]),
    (["info", "@tight_cell.spheres", "--contact-tolerance", "0.01"],
     ["tight_cell.spheres", "lower --contact-tolerance"]),
])
def test_error_messages_name_the_problem_and_the_fix(capsys, files, tmp_path, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)
    rc, _, err = run_cli(capsys, expand(argv, files))
    assert rc == 2
    for word in words:
        assert word in err, err
    assert " 1.155 m" not in err  # the reduced units of the generation are not metres


# ------------------------------------------------------------------ unusual but valid
def _info(capsys, path, *extra):
    rc, out, err = run_cli(capsys, ["info", path, "--json", *extra])
    assert rc == 0, err
    return json.loads(out)


@pytest.mark.parametrize("name", ["ok.spheres", "ok_unusual.spheres", "bom.spheres"])
def test_unusual_yade_text_reads_as_the_plain_one(capsys, files, name):
    """CRLF line ends, comments, blank lines, a clumpId column, a UTF-8 BOM: the same
    two spheres, one contact of 0.02 mm overlap, cell 1e-6 m^3."""
    info = _info(capsys, files[name])
    assert info["n_particles"] == 2 and info["dim"] == 3
    assert info["n_contact_pairs"] == 1 and info["n_contacts"] == 2
    assert info["area_or_volume"] == pytest.approx(1e-6, rel=1e-12)
    assert info["coordination_number"] == 1.0


def test_yade_reference_file_counts(capsys):
    info = _info(capsys, YADE)
    assert (info["n_contact_pairs"], info["n_contacts"], info["rattlers"]) == (297, 594, 2)
    info = _info(capsys, YADE, "--contact-tolerance", "0")
    assert info["n_contact_pairs"] == 297  # every YADE contact overlaps


def test_stale_stored_state_is_not_used(capsys, files):
    """A stored contact state for other contacts is ignored: the mean stress then comes
    from no state (None), not from forces that belong to another contact list."""
    info = _info(capsys, files["stale_state.npz"])
    assert info["n_contact_pairs"] == 1 and info["mean_stress"] is None


def test_negative_looking_numbers_and_equals_forms_parse(capsys):
    """``--kn=1.75e6`` and ``--kn 1.75E+06`` are the same; the bonded bulk modulus of
    uniform strain is sum(k_n l^2)/(9V) exactly."""
    from granmech.contacts import detect_contacts
    from granmech.io import read_packing

    pf = read_packing(YADE)
    cs = detect_contacts(pf.packing)
    expected = 1.75e6 * np.sum(cs.branch**2) / (9 * pf.packing.volume)
    for argv in (["--law", "bonded", "--kn=1.75e6", "--ks=8.8e5"],
                 ["--law=bonded", "--kn", "1.75E+06", "--ks", "880000"]):
        rc, out, err = run_cli(capsys, ["moduli", YADE, *argv, "--json"])
        assert rc == 0, err
        v = np.array(json.loads(out)["voigt_stiffness"])
        assert v[:3, :3].sum() / 9 == pytest.approx(expected, rel=1e-10)


def test_rolling_springs_with_the_simulation_method_are_accepted(capsys):
    rc, out, err = run_cli(capsys, ["moduli", YADE, *BONDED, "--method", "simulation", "--rolling", "1e-6",
                                    "--json"])
    assert rc == 0, err
    res = json.loads(out)
    assert res["law"]["rotational"] == {"torsional": 0.0, "rolling": 1e-6}
    assert res["moduli"]["E_xx"] > 0


def test_preset_name_in_lower_case_and_small_pack(capsys, tmp_path, monkeypatch):
    """``--preset a`` is preset A; 14 one-size disks of 12.7 mm at 17.25 kPa (bonded)."""
    monkeypatch.chdir(tmp_path)
    rc, out, err = run_cli(capsys, ["pack", "--preset", "a", "--n", "14", "--law", "bonded", "--quiet",
                                    "--json", "-o", "p.npz"])
    assert rc == 0, err
    info = json.loads(out)
    assert info["n_particles"] == 14 and info["dim"] == 2
    np.testing.assert_allclose(info["stress"], 17.25e3 * np.eye(2), rtol=0, atol=1e-6 * 17.25e3)
    assert (tmp_path / "p.npz").exists()


def test_version(capsys):
    from granmech.version import __version__

    rc, out, _ = run_cli(capsys, ["--version"])
    assert rc == 0
    assert out.strip() == f"granmech {__version__}"


def test_pack_takes_the_presets_size_spread_unless_told(capsys, tmp_path, monkeypatch):
    """``--preset A`` draws its 10 % spread of diameters; ``--polydispersity 0`` overrides it."""
    from granmech.io import read_packing

    monkeypatch.chdir(tmp_path)
    for spread, name in ((None, "a.npz"), (0.0, "one.npz")):
        extra = [] if spread is None else ["--polydispersity", str(spread)]
        rc, _, err = run_cli(capsys, ["pack", "--preset", "A", "--n", "40", "--law", "bonded", "--quiet", *extra,
                                      "-o", name])
        assert rc == 0, err
        d = 2 * read_packing(name).packing.radii
        if spread is None:
            assert 0.05 < d.std() / d.mean() < 0.15
        else:
            assert np.all(d == d[0])

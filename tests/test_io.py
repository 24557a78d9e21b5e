"""hafpipe.io: round trips and every error a user can cause.

Real-data tests read ``../shared/data`` in place and skip where it is absent.
"""
from __future__ import annotations

import errno
import json
import os
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest
import scipy.io

from hafpipe.errors import InputError
from hafpipe.io import (Document, Matches, atomic_write, camera_centre, check_camera,
                        decompose_projection, guess_match_format, load_json, load_npz,
                        load_truth, projection_matrix, read_adelaide_images, read_adelaide_mat,
                        read_camera, read_homography, read_image, read_json, read_matches,
                        read_matches_txt, read_matrix, read_pts_txt, save_json, save_npz,
                        write_bytes_atomic, write_camera, write_image_atomic, write_json_atomic,
                        write_matches_txt, write_matrix, write_npz_atomic)
from hafpipe.io.atomic import TMP_PREFIX, dumps_json

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def shared(*parts) -> Path:
    path = SHARED.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"shared data not available: {path}")
    return path


def leftovers(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if p.name.startswith(TMP_PREFIX)]


# --------------------------------------------------------------------------- #
# atomic writes
# --------------------------------------------------------------------------- #
class TestAtomic:
    def test_write_and_replace(self, tmp_path):
        p = tmp_path / "a.bin"
        write_bytes_atomic(p, b"first")
        write_bytes_atomic(p, b"second")
        assert p.read_bytes() == b"second"
        assert leftovers(tmp_path) == []

    def test_writer_raising_keeps_old_file(self, tmp_path):
        p = tmp_path / "a.txt"
        p.write_bytes(b"good")

        def writer(f):
            f.write(b"half a fi")
            raise RuntimeError("killed")

        with pytest.raises(RuntimeError, match="killed"):
            atomic_write(p, writer)
        assert p.read_bytes() == b"good"
        assert leftovers(tmp_path) == []

    def test_interrupt_keeps_old_file(self, tmp_path):
        p = tmp_path / "a.txt"
        p.write_bytes(b"good")

        def writer(f):
            f.write(b"x")
            raise KeyboardInterrupt

        with pytest.raises(KeyboardInterrupt):
            atomic_write(p, writer)
        assert p.read_bytes() == b"good"
        assert leftovers(tmp_path) == []

    def test_os_error_propagates(self, tmp_path):
        p = tmp_path / "a.txt"
        p.write_bytes(b"good")

        def writer(f):
            raise OSError(errno.ENOSPC, "No space left on device")

        with pytest.raises(OSError, match="No space"):
            atomic_write(p, writer)
        assert p.read_bytes() == b"good"
        assert leftovers(tmp_path) == []

    def test_no_file_when_new_write_fails(self, tmp_path):
        p = tmp_path / "new.json"
        with pytest.raises(InputError, match="NaN"):
            write_json_atomic(p, {"x": float("nan")})
        assert not p.exists()
        assert leftovers(tmp_path) == []

    def test_missing_folder(self, tmp_path):
        with pytest.raises(InputError, match="does not exist"):
            write_bytes_atomic(tmp_path / "nope" / "a.bin", b"x")

    def test_parent_is_a_file(self, tmp_path):
        (tmp_path / "f").write_bytes(b"")
        with pytest.raises(InputError, match="not a folder"):
            write_bytes_atomic(tmp_path / "f" / "a.bin", b"x")

    def test_destination_is_a_folder(self, tmp_path):
        (tmp_path / "d").mkdir()
        with pytest.raises(InputError, match="is a folder"):
            write_bytes_atomic(tmp_path / "d", b"x")

    def test_unwritable_folder_reported(self, tmp_path, monkeypatch):
        monkeypatch.setattr(os, "access", lambda *a, **k: False)
        with pytest.raises(InputError, match="not writable"):
            write_bytes_atomic(tmp_path / "a.bin", b"x")

    def test_permission_error_on_create(self, tmp_path, monkeypatch):
        import tempfile

        def deny(*a, **k):
            raise PermissionError(errno.EACCES, "Permission denied")

        monkeypatch.setattr(tempfile, "mkstemp", deny)
        with pytest.raises(InputError, match="Permission denied"):
            write_bytes_atomic(tmp_path / "a.bin", b"x")

    @pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                        reason="root can write to read-only folders")
    def test_read_only_folder(self, tmp_path):
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        try:
            with pytest.raises(InputError, match="not writable"):
                write_bytes_atomic(ro / "a.bin", b"x")
        finally:
            ro.chmod(0o755)

    def test_permissions(self, tmp_path):
        p = write_bytes_atomic(tmp_path / "a.bin", b"x")
        umask = os.umask(0o022)
        os.umask(umask)
        assert p.stat().st_mode & 0o777 == 0o666 & ~umask  # as open() would
        p.chmod(0o640)
        write_bytes_atomic(p, b"y")
        assert p.stat().st_mode & 0o777 == 0o640  # a replaced file keeps its mode

    def test_json_layout_and_types(self, tmp_path):
        obj = {"M": np.eye(2), "v": np.float32(0.5), "n": np.int64(3), "s": "é",
               "nested": [{"a": (1, 2)}], "p": Path("a/b")}
        p = write_json_atomic(tmp_path / "a.json", obj)
        text = p.read_text(encoding="utf-8")
        assert '"M": [\n    [1.0, 0.0],\n    [0.0, 1.0]\n  ]' in text
        assert json.loads(text) == {"M": [[1.0, 0.0], [0.0, 1.0]], "v": 0.5, "n": 3, "s": "é",
                                    "nested": [{"a": [1, 2]}], "p": "a/b"}

    def test_json_rejects(self, tmp_path):
        with pytest.raises(InputError, match="a.json"):
            write_json_atomic(tmp_path / "a.json", {"x": np.array([1.0, np.inf])})
        with pytest.raises(InputError, match="cannot store a object"):
            dumps_json({"x": object()})
        with pytest.raises(InputError, match="keys must be strings"):
            dumps_json({1: 2})

    def test_npz_round_trip_and_determinism(self, tmp_path):
        a = np.arange(12.0).reshape(3, 4)
        b = np.array(["x", "yz"])
        p1 = write_npz_atomic(tmp_path / "a.npz", a=a, b=b, c=np.int8(3))
        p2 = write_npz_atomic(tmp_path / "b.npz", a=a, b=b, c=np.int8(3))
        assert p1.read_bytes() == p2.read_bytes()
        with np.load(p1, allow_pickle=False) as z:
            assert sorted(z.files) == ["a", "b", "c"]
            np.testing.assert_array_equal(z["a"], a)
            np.testing.assert_array_equal(z["b"], b)
            assert z["c"].dtype == np.int8
        with zipfile.ZipFile(p1) as zf:
            assert all(i.compress_type == zipfile.ZIP_DEFLATED for i in zf.infolist())

    def test_npz_rejects_object_arrays(self, tmp_path):
        with pytest.raises(InputError, match="pickle"):
            write_npz_atomic(tmp_path / "a.npz", x=np.array([{}, None], dtype=object))
        assert not (tmp_path / "a.npz").exists()

    @pytest.mark.parametrize("ext", [".png", ".pgm", ".ppm", ".jpg"])
    def test_image_round_trip(self, tmp_path, ext):
        rng = np.random.default_rng(0)
        colour = rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)
        image = colour if ext != ".pgm" else colour[:, :, 0].copy()
        p = write_image_atomic(tmp_path / f"a{ext}", image)
        grey, bgr = read_image(p)
        assert grey.shape == (20, 30) and bgr.shape == (20, 30, 3)
        if ext == ".png" or ext == ".ppm":
            np.testing.assert_array_equal(bgr, colour)
        if ext == ".pgm":
            np.testing.assert_array_equal(grey, image)

    def test_image_rejects(self, tmp_path):
        with pytest.raises(InputError, match="unsupported image extension"):
            write_image_atomic(tmp_path / "a.tif", np.zeros((4, 4), np.uint8))
        with pytest.raises(InputError, match="uint8"):
            write_image_atomic(tmp_path / "a.png", np.zeros((4, 4), np.float64))
        with pytest.raises(InputError, match="shape"):
            write_image_atomic(tmp_path / "a.png", np.zeros((4, 4, 2), np.uint8))
        with pytest.raises(InputError, match="shape"):
            write_image_atomic(tmp_path / "a.png", np.zeros((0, 4), np.uint8))
        assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- #
# versioned containers
# --------------------------------------------------------------------------- #
class TestSchema:
    def test_npz_round_trip(self, tmp_path):
        x = np.random.default_rng(1).normal(size=(5, 2))
        p = save_npz(tmp_path / "m.npz", "hafpipe.test", 2, x=x, ids=np.arange(5))
        doc = load_npz(p, "hafpipe.test", max_version=3)
        assert isinstance(doc, Document)
        assert (doc.kind, doc.format_version, doc.path) == ("hafpipe.test", 2, p)
        assert sorted(doc) == ["ids", "x"] and len(doc) == 2 and "x" in doc
        np.testing.assert_array_equal(doc["x"], x)
        with pytest.raises(InputError, match="field 'y' missing in .*m.npz"):
            doc["y"]
        assert "y" not in doc and doc.get("y") is None and doc.get("y", 5) == 5
        assert doc.get("x") is doc["x"] and dict(doc).keys() == {"x", "ids"}
        assert {**doc}.keys() == {"x", "ids"}

    def test_npz_wrong_kind_and_versions(self, tmp_path):
        p = save_npz(tmp_path / "m.npz", "hafpipe.matches", 3, x=np.zeros(2))
        with pytest.raises(InputError, match="holds 'hafpipe.matches', expected 'hafpipe.planes'"):
            load_npz(p, "hafpipe.planes", 3)
        with pytest.raises(InputError, match=r"format version 3, newer .*\(≤ 2\)"):
            load_npz(p, "hafpipe.matches", 2)
        with pytest.raises(InputError, match="older than supported"):
            load_npz(p, "hafpipe.matches", 5, min_version=4)

    def test_npz_bad_files(self, tmp_path):
        with pytest.raises(InputError, match="does not exist"):
            load_npz(tmp_path / "none.npz", "k", 1)
        (tmp_path / "empty.npz").write_bytes(b"")
        with pytest.raises(InputError, match="empty"):
            load_npz(tmp_path / "empty.npz", "k", 1)
        (tmp_path / "junk.npz").write_bytes(os.urandom(200))
        with pytest.raises(InputError, match="junk.npz: not a valid .npz"):
            load_npz(tmp_path / "junk.npz", "k", 1)
        good = save_npz(tmp_path / "good.npz", "k", 1, x=np.random.default_rng(2).normal(size=999))
        data = good.read_bytes()
        (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
        with pytest.raises(InputError, match="cut.npz: not a valid .npz"):
            load_npz(tmp_path / "cut.npz", "k", 1)
        # flip bytes inside the compressed stream (CRC/zlib error, not a traceback)
        bad = bytearray(data)
        for i in range(60, 200):
            bad[i] ^= 0xFF
        (tmp_path / "flip.npz").write_bytes(bytes(bad))
        with pytest.raises(InputError, match="flip.npz"):
            load_npz(tmp_path / "flip.npz", "k", 1)
        (tmp_path / "dir.npz").mkdir()
        with pytest.raises(InputError, match="is a folder"):
            load_npz(tmp_path / "dir.npz", "k", 1)

    def test_npz_foreign_files(self, tmp_path):
        np.savez(tmp_path / "plain.npz", x=np.zeros(3))
        with pytest.raises(InputError, match="not a hafpipe file"):
            load_npz(tmp_path / "plain.npz", "k", 1)
        np.save(tmp_path / "single.npy", np.zeros(3))
        with pytest.raises(InputError, match="single .npy"):
            load_npz(tmp_path / "single.npy", "k", 1)
        np.savez(tmp_path / "pickled.npz", x=np.array([None, {}], dtype=object),
                 kind=np.array("k"), format_version=np.int64(1))
        with pytest.raises(InputError, match="not a valid .npz"):
            load_npz(tmp_path / "pickled.npz", "k", 1)
        np.savez(tmp_path / "badkind.npz", kind=np.array([1, 2]), format_version=np.int64(1))
        with pytest.raises(InputError, match="'kind' is not a string"):
            load_npz(tmp_path / "badkind.npz", "k", 1)
        np.savez(tmp_path / "badver.npz", kind=np.array("k"), format_version=np.float64(1.5))
        with pytest.raises(InputError, match="'format_version' is not an integer"):
            load_npz(tmp_path / "badver.npz", "k", 1)

    def test_save_rejects(self, tmp_path):
        with pytest.raises(InputError, match="reserved"):
            save_npz(tmp_path / "a.npz", "k", 1, kind=np.zeros(1))
        with pytest.raises(InputError, match="reserved"):
            save_json(tmp_path / "a.json", "k", 1, {"format_version": 2})
        for version in (0, -1, 1.0, True, "1"):
            with pytest.raises(InputError, match="positive integer"):
                save_npz(tmp_path / "a.npz", "k", version, x=np.zeros(1))
        with pytest.raises(InputError, match="non-empty string"):
            save_json(tmp_path / "a.json", "", 1, {})
        assert list(tmp_path.iterdir()) == []

    def test_json_round_trip(self, tmp_path):
        p = save_json(tmp_path / "a.json", "hafpipe.test", 1, {"H": np.eye(3), "name": "x"})
        raw = json.loads(p.read_text())
        assert list(raw)[:2] == ["kind", "format_version"]
        doc = load_json(p, "hafpipe.test", 1)
        assert doc.format_version == 1 and doc["name"] == "x"
        np.testing.assert_array_equal(np.array(doc["H"]), np.eye(3))

    def test_json_bad_files(self, tmp_path):
        def write(name, text):
            (tmp_path / name).write_text(text, encoding="utf-8")
            return tmp_path / name

        with pytest.raises(InputError, match="does not exist"):
            load_json(tmp_path / "none.json", "k", 1)
        with pytest.raises(InputError, match="empty"):
            load_json(write("e.json", ""), "k", 1)
        with pytest.raises(InputError, match=r"invalid JSON at line 3, column 1"):
            load_json(write("bad.json", '{"kind": "k",\n "format_version": 1,\n}'), "k", 1)
        with pytest.raises(InputError, match="NaN is not valid JSON"):
            load_json(write("nan.json", '{"kind": "k", "format_version": 1, "x": NaN}'), "k", 1)
        with pytest.raises(InputError, match="top level"):
            load_json(write("list.json", "[1, 2]"), "k", 1)
        with pytest.raises(InputError, match="not a hafpipe file"):
            load_json(write("nohead.json", '{"x": 1}'), "k", 1)
        with pytest.raises(InputError, match="holds 'other'"):
            load_json(write("kind.json", '{"kind": "other", "format_version": 1}'), "k", 1)
        for v in ('"1"', "1.5", "true"):
            with pytest.raises(InputError, match="must be an integer"):
                load_json(write("v.json", f'{{"kind": "k", "format_version": {v}}}'), "k", 1)
        with pytest.raises(InputError, match="newer"):
            load_json(write("new.json", '{"kind": "k", "format_version": 9}'), "k", 1)
        (tmp_path / "bin.json").write_bytes(b"\xff\xfe\x00garbage")
        with pytest.raises(InputError, match="not UTF-8"):
            read_json(tmp_path / "bin.json")


# --------------------------------------------------------------------------- #
# images
# --------------------------------------------------------------------------- #
class TestImages:
    def test_grey_colour_alpha_16bit(self, tmp_path):
        rng = np.random.default_rng(3)
        grey = rng.integers(0, 256, (12, 17), dtype=np.uint8)
        colour = rng.integers(0, 256, (12, 17, 3), dtype=np.uint8)
        cv2.imwrite(str(tmp_path / "g.png"), grey)
        cv2.imwrite(str(tmp_path / "c.png"), colour)
        cv2.imwrite(str(tmp_path / "a.png"), np.dstack([colour, grey]))
        cv2.imwrite(str(tmp_path / "g16.png"), grey.astype(np.uint16) * 257)
        cv2.imwrite(str(tmp_path / "c16.png"), colour.astype(np.uint16) * 257)
        g, c = read_image(tmp_path / "g.png")
        np.testing.assert_array_equal(g, grey)
        np.testing.assert_array_equal(c, np.dstack([grey] * 3))
        g, c = read_image(tmp_path / "c.png")
        np.testing.assert_array_equal(c, colour)
        np.testing.assert_array_equal(g, cv2.cvtColor(colour, cv2.COLOR_BGR2GRAY))
        _, c = read_image(tmp_path / "a.png")
        np.testing.assert_array_equal(c, colour)
        g, c = read_image(tmp_path / "g16.png")
        assert g.dtype == np.uint8
        np.testing.assert_array_equal(g, grey)
        _, c = read_image(tmp_path / "c16.png")
        np.testing.assert_array_equal(c, colour)

    def test_uppercase_extension_and_jpeg(self, tmp_path):
        img = np.full((8, 8, 3), 128, np.uint8)
        cv2.imwrite(str(tmp_path / "x.jpg"), img)
        (tmp_path / "x.jpg").rename(tmp_path / "X.JPEG")
        g, c = read_image(tmp_path / "X.JPEG")
        assert g.shape == (8, 8) and abs(int(c[4, 4, 0]) - 128) <= 2

    def test_errors(self, tmp_path):
        with pytest.raises(InputError, match="does not exist"):
            read_image(tmp_path / "none.png")
        (tmp_path / "empty.png").write_bytes(b"")
        with pytest.raises(InputError, match="empty"):
            read_image(tmp_path / "empty.png")
        (tmp_path / "junk.jpg").write_bytes(b"this is not a jpeg at all")
        with pytest.raises(InputError, match="cannot decode image .*junk.jpg"):
            read_image(tmp_path / "junk.jpg")
        ok, buf = cv2.imencode(".png", np.random.default_rng(4).integers(
            0, 256, (64, 64, 3), dtype=np.uint8))
        (tmp_path / "cut.png").write_bytes(buf.tobytes()[:300])
        with pytest.raises(InputError, match="corrupt, truncated"):
            read_image(tmp_path / "cut.png")
        (tmp_path / "a.gif").write_bytes(b"GIF89a")
        with pytest.raises(InputError, match="unsupported extension"):
            read_image(tmp_path / "a.gif")
        (tmp_path / "d.png").mkdir()
        with pytest.raises(InputError, match="is a folder"):
            read_image(tmp_path / "d.png")

    @pytest.mark.shared_data
    def test_real_ppm_and_pgm(self):
        g, c = read_image(shared("oxford_affine", "graf", "img1.ppm"))
        assert g.shape == (640, 800) and c.shape == (640, 800, 3)
        g, c = read_image(shared("vgg", "model_house", "images", "house.000.pgm"))
        assert g.shape == (576, 768)
        np.testing.assert_array_equal(c[:, :, 0], g)


# --------------------------------------------------------------------------- #
# cameras and matrices
# --------------------------------------------------------------------------- #
def random_camera(rng):
    K = np.array([[rng.uniform(400, 900), rng.uniform(-2, 2), rng.uniform(200, 400)],
                  [0.0, rng.uniform(400, 900), rng.uniform(150, 300)], [0.0, 0.0, 1.0]])
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    return K, R, rng.normal(size=3) * 5


class TestCameras:
    def test_round_trip_exact(self, tmp_path):
        K, R, t = random_camera(np.random.default_rng(5))
        P = projection_matrix(K, R, t)
        p = write_camera(tmp_path / "c.P", P)
        assert len(p.read_text().splitlines()) == 3
        np.testing.assert_array_equal(read_camera(p), P)

    def test_tolerant_layout(self, tmp_path):
        p = tmp_path / "c.P"
        p.write_text("\n1 0 0 0\n\n  0\t1 0 0  \n0 0 1 2\n\n\n")
        np.testing.assert_array_equal(read_camera(p), np.hstack([np.eye(3), [[0], [0], [2]]]))

    @pytest.mark.parametrize("text, match", [
        ("1 0 0 0\n0 1 0\n0 0 1 0\n", r"line 2: expected 4 numbers per row .* found 3"),
        ("1 0 0 0\n0 1 0 0\n", r"expected 3 rows .* found 2"),
        ("1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", r"expected 3 rows .* found 4"),
        ("1 0 0 0\n0 1 x 0\n0 0 1 0\n", r"line 2: 'x' is not a number"),
        ("1 0 0 0\n0 1 0 0\n0 0 nan 0\n", r"line 3: camera matrix contains NaN or inf"),
        ("1 0 0 0\n0 1 0 inf\n0 0 1 0\n", r"line 2: camera matrix contains NaN or inf"),
        ("1 0 0 0\n2 0 0 0\n0 0 1 0\n", r"rank-deficient"),
        ("0 0 0 0\n0 0 0 0\n0 0 0 0\n", r"rank-deficient"),
        ("\n\n  \n", r"is empty"),
        ("# only a comment\n", r"holds no numbers"),
    ])
    def test_malformed(self, tmp_path, text, match):
        p = tmp_path / "c.P"
        p.write_text(text)
        with pytest.raises(InputError, match=match):
            read_camera(p)

    def test_missing_empty_binary(self, tmp_path):
        with pytest.raises(InputError, match="does not exist"):
            read_camera(tmp_path / "none.P")
        (tmp_path / "e.P").write_bytes(b"")
        with pytest.raises(InputError, match="empty"):
            read_camera(tmp_path / "e.P")
        (tmp_path / "b.P").write_bytes(b"\x00\xff\xfe\x81")
        with pytest.raises(InputError, match="not a text file"):
            read_camera(tmp_path / "b.P")

    def test_check_and_write_reject(self, tmp_path):
        with pytest.raises(InputError, match=r"shape \(3, 4\)"):
            check_camera(np.eye(3))
        with pytest.raises(InputError, match="NaN"):
            check_camera(np.full((3, 4), np.nan))
        with pytest.raises(InputError, match="numeric"):
            check_camera([["a"] * 4] * 3)
        with pytest.raises(InputError, match="rank-deficient"):
            write_camera(tmp_path / "c.P", np.zeros((3, 4)))
        assert not (tmp_path / "c.P").exists()

    def test_decompose(self):
        rng = np.random.default_rng(6)
        for _ in range(20):
            K, R, t = random_camera(rng)
            sign = rng.choice([-1, 1])
            P = projection_matrix(K, R, t) * sign * rng.uniform(0.01, 100)
            K2, R2, t2 = decompose_projection(P)
            # the sign of P is kept: P = λ K [±R | ±t] with λ > 0
            np.testing.assert_allclose(K2, K, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(R2, sign * R, atol=1e-12)
            np.testing.assert_allclose(t2, sign * t, atol=1e-9)
            assert np.sign(np.linalg.det(R2)) == sign
            np.testing.assert_allclose(camera_centre(P), -R.T @ t, atol=1e-9)
        affine = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])
        with pytest.raises(InputError, match="camera at infinity"):
            decompose_projection(affine)

    @pytest.mark.shared_data
    def test_oxford_model_house(self):
        folder = shared("vgg", "model_house", "3D")
        P = read_camera(folder / "house.000.P")
        assert P.shape == (3, 4)
        K, R, t = decompose_projection(P)
        # a mirrored world frame: det P[:, :3] < 0, so R is a reflection
        assert K[0, 0] > 0 and K[1, 1] > 0 and abs(np.linalg.det(R) + 1) < 1e-12
        # the 3D points are in front of the camera and project onto the image
        X = np.loadtxt(folder / "house.p3d")
        assert np.all(X @ R[2] + t[2] > 0)
        # reprojection onto the matched corners (README: 0.27–0.51 px mean)
        table = np.loadtxt(folder.parent / "2D" / "house.nview-corners", dtype=np.int64)
        for k in range(5):
            Pk = read_camera(folder / f"house.00{k}.P")
            corners = np.loadtxt(folder.parent / "2D" / f"house.00{k}.corners")
            seen = table[:, k] >= 0
            x = np.c_[X[seen], np.ones(seen.sum())] @ Pk.T
            err = np.linalg.norm(x[:, :2] / x[:, 2:] - corners[table[seen, k]], axis=1)
            assert seen.sum() > 100 and err.mean() < 1.0


class TestMatrices:
    def test_round_trip_with_header(self, tmp_path):
        M = np.random.default_rng(7).normal(size=(3, 3))
        p = write_matrix(tmp_path / "H.txt", M, header="a homography\nx2 ≃ H x1")
        assert p.read_text(encoding="utf-8").startswith("# a homography\n# x2 ≃ H x1\n")
        np.testing.assert_array_equal(read_matrix(p, (3, 3)), M)
        np.testing.assert_array_equal(read_homography(p), M)

    def test_rejects(self, tmp_path):
        with pytest.raises(InputError, match="NaN"):
            write_matrix(tmp_path / "a.txt", [[np.nan]])
        with pytest.raises(InputError, match="2-D"):
            write_matrix(tmp_path / "a.txt", np.zeros(3))
        (tmp_path / "s.txt").write_text("1 2 3\n2 4 6\n0 0 1\n")
        with pytest.raises(InputError, match="singular"):
            read_homography(tmp_path / "s.txt")
        (tmp_path / "c.txt").write_text("1, 0, 0\n0, 1, 0\n0, 0, 1\n")  # commas tolerated
        np.testing.assert_array_equal(read_homography(tmp_path / "c.txt"), np.eye(3))

    @pytest.mark.shared_data
    def test_real_homographies(self):
        H = read_homography(shared("oxford_affine", "graf", "H1to2p"))
        assert H.shape == (3, 3) and abs(H[2, 2] - 1) < 1e-9
        H = read_homography(shared("homogr", "adam", "adam_model.txt"))
        assert abs(H[2, 2] - 1) < 1e-9


# --------------------------------------------------------------------------- #
# matches
# --------------------------------------------------------------------------- #
def sample_matches(n=6, labels=True, seed=8):
    rng = np.random.default_rng(seed)
    return Matches(rng.uniform(0, 640, (n, 2)), rng.uniform(0, 480, (n, 2)),
                   rng.integers(0, 3, n) if labels else None)


class TestMatches:
    def test_container_validation(self):
        m = sample_matches()
        assert len(m) == 6 and m.labels.dtype == np.int64
        assert Matches([[0, 0]], [[1, 1]], np.array([2.0])).labels.tolist() == [2]
        with pytest.raises(InputError, match="x2 has 2 rows"):
            Matches(np.zeros((3, 2)), np.zeros((2, 2)))
        with pytest.raises(InputError, match="labels must have shape"):
            Matches(np.zeros((3, 2)), np.zeros((3, 2)), [1, 2])
        with pytest.raises(InputError, match="integers"):
            Matches(np.zeros((1, 2)), np.zeros((1, 2)), [0.5])
        with pytest.raises(InputError, match="NaN"):
            Matches([[np.nan, 0]], [[0, 0]])
        with pytest.raises(Exception):
            m.x1 = None  # frozen

    @pytest.mark.parametrize("labels", [True, False])
    def test_txt_round_trip(self, tmp_path, labels):
        m = sample_matches(labels=labels)
        p = write_matches_txt(tmp_path / "m.txt", m, header="from a test")
        r = read_matches(p)
        np.testing.assert_array_equal(r.x1, m.x1)
        np.testing.assert_array_equal(r.x2, m.x2)
        if labels:
            np.testing.assert_array_equal(r.labels, m.labels)
        else:
            assert r.labels is None

    def test_txt_comments_and_blank_lines(self, tmp_path):
        p = tmp_path / "m.txt"
        p.write_text("# x1 y1 x2 y2 label\n\n1 2 3 4 1  # first\n   \n5 6 7 8 0\n")
        m = read_matches_txt(p)
        np.testing.assert_array_equal(m.x1, [[1, 2], [5, 6]])
        np.testing.assert_array_equal(m.x2, [[3, 4], [7, 8]])
        assert m.labels.tolist() == [1, 0]

    @pytest.mark.parametrize("text, match", [
        ("1 2 3 4\n1 2 3 4 5\n", r"m.txt, line 2: 5 numbers, but line 1 has 4"),
        ("1 2 3\n", r"line 1: expected x1 y1 x2 y2 \[label\] \(4 or 5 numbers\), found 3"),
        ("1 2 3 4 5 6 7\n", r"found 7"),
        ("1 2 3 4\n\n1 2 three 4\n", r"line 3: 'three' is not a number"),
        ("1 2 3 4\n1 nan 3 4\n", r"line 2: NaN or inf"),
        ("1 2 3 4 1.5\n", r"line 1: label 1.5 is not an integer"),
        ("# nothing\n\n", r"holds no numbers"),
        ("", r"is empty"),
    ])
    def test_txt_malformed(self, tmp_path, text, match):
        p = tmp_path / "m.txt"
        p.write_text(text)
        with pytest.raises(InputError, match=match):
            read_matches_txt(p)

    def test_pts(self, tmp_path):
        p = tmp_path / "s_pts.txt"
        p.write_text("10 20 1 30 40 1 1\n2 4 2 6 8 2 0\n")
        m = read_matches(p)
        np.testing.assert_array_equal(m.x1, [[10, 20], [1, 2]])
        np.testing.assert_array_equal(m.x2, [[30, 40], [3, 4]])
        assert m.labels.tolist() == [1, 0]
        p.write_text("10 20 1 30 40 1\n")
        assert read_pts_txt(p).labels is None
        p.write_text("10 20 0 30 40 1 1\n")
        with pytest.raises(InputError, match="line 1: homogeneous coordinate is 0"):
            read_pts_txt(p)
        p.write_text("10 20 1 30 40 1 1\n10 20 1 30\n")
        with pytest.raises(InputError, match="line 2"):
            read_pts_txt(p)
        p.write_text("10 20 30 40\n")
        with pytest.raises(InputError, match=r"6 or 7 numbers"):
            read_pts_txt(p)

    def test_adelaide_mat(self, tmp_path):
        m = sample_matches(n=5)
        data = np.vstack([m.x1.T, np.ones(5), m.x2.T, np.ones(5)])
        img = np.random.default_rng(9).integers(0, 256, (6, 7, 3), dtype=np.uint8)
        p = tmp_path / "seq.mat"
        scipy.io.savemat(p, {"data": data, "label": m.labels[None].astype(np.uint8),
                             "img1": img, "img2": img[::-1].copy()})
        r = read_matches(p)
        np.testing.assert_allclose(r.x1, m.x1)
        np.testing.assert_allclose(r.x2, m.x2)
        np.testing.assert_array_equal(r.labels, m.labels)
        a, b = read_adelaide_images(p)
        np.testing.assert_array_equal(a, img[:, :, ::-1])  # RGB → BGR
        np.testing.assert_array_equal(b, img[::-1, :, ::-1])
        scipy.io.savemat(p, {"data": data})
        assert read_adelaide_mat(p).labels is None

    @pytest.mark.parametrize("content, match", [
        ({"im_pos1": np.zeros((3, 2))}, r"no variable 'data' \(found \['im_pos1'\]\)"),
        ({"data": np.zeros((4, 3))}, r"'data' must be 6×N .* got 4×3"),
        ({"data": np.ones((6, 3)), "label": np.zeros((1, 2))}, r"'label' must be 1×3"),
        ({"data": np.ones((6, 3)), "label": np.array([[0, 0.5, 1]])}, r"'label' entry 1"),
        ({"data": np.array([[1, 2], [1, 2], [1, 1], [1, np.nan], [1, 2], [1, 1.0]])},
         r"'data' column 1 contains NaN"),
        ({"data": np.array([[1.0], [2], [0], [1], [2], [1]])},
         r"'data' column 0: homogeneous coordinate is 0"),
        ({"data": "text"}, r"'data' is not a numeric array"),
    ])
    def test_adelaide_mat_malformed(self, tmp_path, content, match):
        p = tmp_path / "bad.mat"
        scipy.io.savemat(p, content)
        with pytest.raises(InputError, match=match):
            read_adelaide_mat(p)

    def test_mat_bad_files(self, tmp_path):
        with pytest.raises(InputError, match="does not exist"):
            read_adelaide_mat(tmp_path / "none.mat")
        (tmp_path / "e.mat").write_bytes(b"")
        with pytest.raises(InputError, match="empty"):
            read_adelaide_mat(tmp_path / "e.mat")
        (tmp_path / "j.mat").write_bytes(os.urandom(300))
        with pytest.raises(InputError, match="j.mat: not a valid MATLAB file"):
            read_adelaide_mat(tmp_path / "j.mat")
        scipy.io.savemat(tmp_path / "i.mat", {"img1": np.zeros((2, 2))})
        with pytest.raises(InputError, match="H×W×3 uint8"):
            read_adelaide_images(tmp_path / "i.mat")

    def test_format_guess(self):
        assert guess_match_format("a/seq.MAT") == "adelaide-mat"
        assert guess_match_format("seq_pts.txt") == "pts"
        assert guess_match_format("m.txt") == "txt"
        with pytest.raises(InputError, match="cannot tell the format"):
            guess_match_format("m.bin")
        with pytest.raises(InputError, match="unknown matches format"):
            read_matches("m.txt", fmt="xml")

    @pytest.mark.shared_data
    def test_adelaidermf_real(self):
        root = shared("adelaidermf_h")
        seqs = sorted(p.name for p in root.iterdir() if (p / f"{p.name}.mat").exists())
        assert len(seqs) >= 1
        for seq in seqs:
            m = read_matches(root / seq / f"{seq}.mat")
            t = read_matches(root / seq / f"{seq}_pts.txt")
            assert len(m) == len(t) > 50
            # the text file rounds to ~5 significant digits
            np.testing.assert_allclose(m.x1, t.x1, atol=0.006)
            np.testing.assert_allclose(m.x2, t.x2, atol=0.006)
            np.testing.assert_array_equal(m.labels, t.labels)
            assert m.labels.min() == 0 and m.labels.max() >= 1
        a, _ = read_adelaide_images(root / "barrsmith" / "barrsmith.mat")
        _, png = read_image(root / "barrsmith" / "barrsmithA.png")
        np.testing.assert_array_equal(a, png)

    @pytest.mark.shared_data
    def test_homogr_real(self):
        root = shared("homogr")
        m = read_matches(root / "adam" / "adam_pts.txt")
        assert set(np.unique(m.labels)) <= {0, 1} and (m.labels == 1).sum() >= 4
        # the annotated points fit the model, which maps B to A: x_A ≃ H x_B
        H = read_homography(root / "adam" / "adam_model.txt")
        gt = m.labels == 1
        xb = np.c_[m.x2[gt], np.ones(gt.sum())] @ H.T
        err = np.linalg.norm(xb[:, :2] / xb[:, 2:] - m.x1[gt], axis=1)
        assert np.median(err) < 2.0


# --------------------------------------------------------------------------- #
# truth files
# --------------------------------------------------------------------------- #
def minimal_truth() -> dict:
    return {"image_size": [4, 3], "K1": np.eye(3), "K2": np.eye(3), "R": np.eye(3),
            "t": [1.0, 0, 0], "P1": np.eye(3, 4), "P2": np.eye(3, 4), "F": np.eye(3),
            "planes": [{"id": 1, "name": "p", "normal": [0, 0, 1.0], "d": 2.0, "H": np.eye(3),
                        "corners": np.zeros((4, 3))}],
            "files": {"image_1": "a.png"}, "note": "kept"}


class TestTruth:
    def test_round_trip(self, tmp_path):
        from hafpipe.io import save_truth
        p = save_truth(tmp_path / "truth.json", minimal_truth())
        t = load_truth(p)
        assert t.image_size == (4, 3) and t.plane(1).name == "p" and t.plane(1).d == 2.0
        assert t.path("image_1") == tmp_path / "a.png" and t.extra == {"note": "kept"}
        with pytest.raises(InputError, match="no plane with id 7"):
            t.plane(7)
        with pytest.raises(InputError, match="no 'labels_1' file"):
            t.path("labels_1")

    @pytest.mark.parametrize("edit, match", [
        (lambda d: d.pop("K1"), r"field 'K1' missing"),
        (lambda d: d.update(R=np.eye(2)), r"'R' must have shape \(3, 3\)"),
        (lambda d: d.update(t=[1.0, "x", 0]), r"'t' is not a numeric array"),
        (lambda d: d.update(planes=[]), r"'planes' must be a non-empty list"),
        (lambda d: d["planes"][0].pop("d"), r"field planes\[0\].'d' missing"),
        (lambda d: d["planes"][0].update(H=np.zeros((2, 2))), r"planes\[0\].'H' must have"),
        (lambda d: d.update(files=[1]), r"'files' must be an object"),
    ])
    def test_malformed(self, tmp_path, edit, match):
        from hafpipe.io import save_truth
        d = minimal_truth()
        edit(d)
        p = save_truth(tmp_path / "truth.json", d)
        with pytest.raises(InputError, match=match):
            load_truth(p)

    def test_nan_in_file(self, tmp_path):
        p = tmp_path / "truth.json"
        p.write_text('{"kind": "hafpipe.scene_truth", "format_version": 1, "K1": [Infinity]}')
        with pytest.raises(InputError, match="Infinity is not valid JSON"):
            load_truth(p)


# -- the run folder's stage files (io.runfiles, io.results) ---------------------

def _match_set(n=5, seed=0):
    from hafpipe.io.runfiles import MatchSet

    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, 2, 2))
    A[0] = np.nan  # a match without a frame
    return MatchSet(x1=rng.uniform(0, 100, (n, 2)), x2=rng.uniform(0, 100, (n, 2)), A=A,
                    ratio=rng.uniform(0, 1, n), size1=np.full(n, np.nan),
                    labels=np.full(n, -1), source="asift", fingerprint="f" * 64, seconds=1.5)


def test_match_set_round_trip_is_byte_stable(tmp_path):
    from hafpipe.io.runfiles import MatchSet

    m = _match_set()
    p1, p2 = m.save(tmp_path / "a.npz"), tmp_path / "b.npz"
    back = MatchSet.load(p1)
    assert back.source == "asift" and back.fingerprint == "f" * 64 and back.seconds == 1.5
    assert np.array_equal(back.A, m.A, equal_nan=True) and back.labels.dtype == np.int64
    back.save(p2)
    assert p1.read_bytes() == p2.read_bytes()
    # The file keeps the layout docs/formats.md gives (names and order).
    with np.load(p1) as z:
        assert z.files == ["kind", "format_version", "fingerprint", "source", "seconds", "x1",
                           "x2", "A", "ratio", "size1", "labels"]


def test_stage_file_containers_validate_and_read_like_the_old_dicts(tmp_path):
    from hafpipe.io.runfiles import Fundamental, Planes

    m = _match_set()
    assert m["x1"] is m.x1 and "A" in m and set(dict(m)) >= {"x1", "x2", "A", "labels"}
    with pytest.raises(InputError, match="x2"):
        type(m)(x1=m.x1, x2=m.x2[:3], A=m.A, ratio=m.ratio, size1=m.size1, labels=m.labels,
                source="asift")
    with pytest.raises(InputError, match="refer to plane"):
        Planes(labels=np.array([0, 1, 2]), H=np.stack([np.eye(3)] * 2), min_support=1)
    with pytest.raises(InputError, match="needs K1"):
        Fundamental(F=np.eye(3), inliers=np.ones(3, bool), source="magsac", calibrated=True)
    f = Fundamental(F=np.eye(3), inliers=np.ones(3, bool), source="magsac", calibrated=False,
                    fingerprint="0" * 64, seconds=0.1)
    assert f.calibration is None and "K1" not in f
    back = Fundamental.load(f.save(tmp_path / "f.npz"))
    assert not back.calibrated and back.K1 is None and back.inliers.dtype == bool
    with pytest.raises(InputError, match="expected 'hafpipe.planes'"):
        Planes.load(tmp_path / "f.npz")
    with pytest.raises(ValueError, match="no fingerprint"):
        Planes(labels=np.array([0]), H=np.eye(3)[None], min_support=1).save(tmp_path / "p.npz")


def test_json_result_files_round_trip(tmp_path):
    from hafpipe.io.results import Estimates, Normals, RenderFiles

    est = Estimates(planes=[{"id": 0, "n_inliers": 2, "inliers": [0, 1],
                             "methods": {"ha": {"H": np.eye(3).tolist()}}}],
                    fingerprint="e" * 64, seconds=2.0)
    p = est.save(tmp_path / "estimates.json")
    assert list(json.loads(p.read_text())) == ["kind", "format_version", "fingerprint",
                                               "planes", "seconds"]
    assert Estimates.load(p) == est
    with pytest.raises(InputError, match="id, inliers and methods"):
        Estimates(planes=[{"id": 0}])
    n = Normals(planes=[{"id": 0, "normal": [0.0, 0.0, 1.0]}, {"id": 1, "normal": None}],
                fingerprint="n" * 64, seconds=0.5)
    assert list(Normals.load(n.save(tmp_path / "normals.json")).by_id()) == [0]
    r = RenderFiles(files=["a.png"], fingerprint="r" * 64, seconds=0.1)
    assert RenderFiles.load(r.save(tmp_path / "render.json")).files == ["a.png"]


def test_containers_saved_outside_the_runner_have_no_seconds(tmp_path):
    from hafpipe.io.results import Estimates, Normals, RenderFiles
    from hafpipe.io.runfiles import Planes

    for c, name in ((Estimates(planes=[], fingerprint="f"), "estimates.json"),
                    (Normals(fingerprint="f"), "normals.json"),
                    (RenderFiles(files=[], fingerprint="f"), "render.json")):
        assert c.seconds is None
        back = type(c).load(c.save(tmp_path / name))
        assert back.seconds is None and back.fingerprint == "f"
    p = Planes(labels=np.array([0, -1]), H=np.eye(3)[None], min_support=1, fingerprint="f")
    back = Planes.load(p.save(tmp_path / "planes.npz"))
    assert back.seconds is None and back.labels.tolist() == [0, -1]

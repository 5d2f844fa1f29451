"""Structure descriptors (dolfdens.tissue.descriptors) on small arrangements whose values are known."""
from __future__ import annotations

import numpy as np
import pytest

from dolfdens.tissue import descriptors
from dolfdens.tissue.geometry import TissueGeometry, Tracheid
from tests.paths import MESHES


def grid_centres(n_files: int, n_rows: int, width: float = 30.0, pitch: float = 40.0,
                 shift: float = 0.0) -> np.ndarray:
    """Centres of a regular grid of cells; file j shifted radially by j·shift (µm)."""
    j, k = np.meshgrid(np.arange(n_files), np.arange(n_rows), indexing="ij")
    return np.column_stack([(j * width).ravel(), (k * pitch + j * shift).ravel()])


def rectangle(x0: float, y0: float, x1: float, y1: float, spacing: float = 0.25) -> np.ndarray:
    """A counter-clockwise rectangle sampled every ~``spacing`` µm."""
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]])
    pieces = []
    for a, b in zip(corners[:-1], corners[1:]):
        n = max(int(np.ceil(np.linalg.norm(b - a) / spacing)), 1)
        pieces.append(a + (b - a) * np.linspace(0, 1, n, endpoint=False)[:, None])
    return np.vstack(pieces)


def test_a_regular_grid_is_straight_files_of_aligned_cells():
    centres = grid_centres(4, 5)
    links = descriptors.link_files(centres)
    files = descriptors.files_from_links(links, len(centres))
    assert len(links) == 4 * 4 and len(files) == 4 and all(len(f) == 5 for f in files)
    assert np.allclose(descriptors.file_step_angles(centres, links), 0.0)
    assert np.allclose(descriptors.file_tortuosities(centres, files), 1.0)
    offsets = descriptors.neighbour_file_offsets(centres, links)
    assert np.allclose(offsets[centres[:, 0] < 90], 0.0)  # the last file has no file on its right
    assert np.isnan(offsets[centres[:, 0] == 90]).all()


@pytest.mark.parametrize("fraction", [0.2, 0.5])
def test_offset_files_give_the_offset_over_the_pitch(fraction):
    centres = grid_centres(3, 6, shift=fraction * 40.0)
    links = descriptors.link_files(centres)
    offsets = descriptors.neighbour_file_offsets(centres, links)
    assert np.nanmax(np.abs(offsets - fraction)) < 1e-12


def test_a_zigzag_file_has_the_step_angles_and_tortuosity_of_its_zigzag():
    """Centres alternating ±a tangentially, pitch p: steps at ±atan(2a/p), tortuosity √(p² + 4a²)/p."""
    a, p, n = 3.0, 40.0, 7
    centres = np.column_stack([a * (-1.0) ** np.arange(n), p * np.arange(n)])
    links = descriptors.link_files(centres)
    angles = descriptors.file_step_angles(centres, links)
    assert np.allclose(np.abs(angles), np.degrees(np.arctan(2 * a / p)))
    files = descriptors.files_from_links(links, n)
    assert descriptors.file_tortuosities(centres, files) == pytest.approx([np.hypot(p, 2 * a) / p])


def test_cells_beside_or_far_above_are_not_linked():
    """A tangential neighbour (Δx > 0.35 Δy) and a centre beyond 80 µm are not in the same file."""
    centres = np.array([[0.0, 0.0], [30.0, 5.0], [0.0, 95.0]])
    assert len(descriptors.link_files(centres)) == 0


def test_size_steps_of_a_geometric_file():
    centres = grid_centres(1, 5)
    links = descriptors.link_files(centres)
    areas = 500.0 * 1.1 ** np.arange(5)
    assert np.allclose(descriptors.size_steps(areas, links), np.log(1.1))


def test_sides_of_a_rectangle_and_a_sheared_lumen():
    lumen = rectangle(0, 0, 20, 30)
    sides = descriptors.lumen_sides(lumen)
    assert set(sides) == {"left", "right", "top", "bottom"}
    assert np.allclose(sides["right"][:, 0], 20) and np.ptp(sides["right"][:, 1]) == pytest.approx(30)
    for name, points in sides.items():
        assert descriptors.side_tilt(points, name) == pytest.approx(0.0, abs=1e-9)
        assert descriptors.side_tortuosity(points) == pytest.approx(1.0)
    # shear x → x + y·tan 8°: the radial sides tilt by 8° towards +T, the tangential ones stay level
    shear = np.tan(np.radians(8.0))
    sheared = lumen + np.column_stack([shear * lumen[:, 1], np.zeros(len(lumen))])
    sides = descriptors.lumen_sides(sheared)
    assert descriptors.side_tilt(sides["right"], "right") == pytest.approx(8.0, abs=1e-6)
    assert descriptors.side_tilt(sides["left"], "left") == pytest.approx(8.0, abs=1e-6)
    assert descriptors.side_tilt(sides["top"], "top") == pytest.approx(0.0, abs=1e-6)


def test_a_wavy_side_is_longer_than_its_chord():
    """A side y ↦ a·sin(2πy/λ) over one wavelength has the tortuosity of its arc length."""
    y = np.linspace(0.0, 30.0, 601)
    points = np.column_stack([1.5 * np.sin(2 * np.pi * y / 30.0), y])
    slope = 1.5 * 2 * np.pi / 30.0 * np.cos(2 * np.pi * y / 30.0)
    integrand = np.sqrt(1 + slope ** 2)
    expected = np.sum(0.5 * (integrand[1:] + integrand[:-1]) * np.diff(y)) / 30.0  # trapezoidal rule
    assert descriptors.side_tortuosity(points) == pytest.approx(expected, rel=1e-5)


def test_double_walls_between_two_lumens_and_free_sides():
    """Two lumens 6 µm apart along T: the facing radial sides measure 6 µm of double wall; the
    sides facing the free surface have none."""
    first = Tracheid(1, rectangle(-3, -3, 23, 33), rectangle(0, 0, 20, 30), 3.0)
    second = Tracheid(2, rectangle(23, -3, 49, 33), rectangle(26, 0, 46, 30), 3.0)
    geometry = TissueGeometry([first, second], [rectangle(-3.35, -3.35, 49.35, 33.35)], [], 0.35)
    sides = descriptors.side_measures(geometry)
    facing = ((sides.tracheid == 0) & (sides.side == "right")) | ((sides.tracheid == 1) & (sides.side == "left"))
    assert np.allclose(sides.double_wall_um[facing], 6.0, atol=0.05)
    assert np.isnan(sides.double_wall_um[~facing]).all()
    d = descriptors.describe_geometry(geometry)
    assert d.radial_double_wall_um == pytest.approx(6.0, abs=0.05) and np.isnan(d.tangential_double_wall_um)
    assert d.sides_radial == 4 and d.sides_tangential == 4


def test_table_groups_are_linked_apart():
    """Two rings whose coordinates overlap are measured separately: no link crosses them."""
    ring = grid_centres(3, 4)
    centres = np.vstack([ring, ring + [0.0, 20.0]])
    groups = np.repeat([2007, 2008], len(ring))
    rows = descriptors.describe_table(centres, np.full(len(centres), 500.0), groups)
    assert [r.links for r in rows] == [9, 9]
    assert all(r.neighbour_file_offset == 0.0 for r in rows)


# --------------------------------------------------------------------------------------------
# the references and the grown tissue against them


def test_the_frozen_references_are_what_the_data_give(real_data):
    """TABLE_REFERENCE and IMAGE_REFERENCE are recomputed from the tracheid table and the
    committed segmentation of the micrograph (to their 4 stored decimals)."""
    from dolfdens.tissue import morphometry

    m = morphometry.read_morphometry(real_data / "spruce_tracheid_morphometry.csv")
    classes = morphometry.classify(m)
    centres = np.column_stack([m.x, m.y])
    for k, name in enumerate(morphometry.TISSUES):
        computed = descriptors.table_reference(centres, m.lumen_area, m.wall_thickness, m.year, classes == k)
        assert set(computed) == set(descriptors.TABLE_REFERENCE[name])
        for key, values in computed.items():
            assert descriptors.TABLE_REFERENCE[name][key] == pytest.approx(values, abs=1.01e-4), (name, key)
    image = descriptors.image_reference(TissueGeometry.load(MESHES / "conifer_earlywood.geometry.json"))
    assert set(image) == set(descriptors.IMAGE_REFERENCE)
    for key, values in image.items():
        assert descriptors.IMAGE_REFERENCE[key] == pytest.approx(values, abs=1.01e-4), key


#: Where the grown TW and LW miss the data (docs/tissue.md, "Structure"): the micrograph is
#: earlywood, so their wall shapes follow earlywood's; the rest are small differences.
KNOWN_MISSES = {
    "TW": {"neighbour_file_offset",  # grown 0.24, table 0.28–0.31: real TW files are offset more than at random
           "size_step_log_sd",  # grown 0.19, table 0.195–0.25
           "file_tortuosity",  # 1.0011 against 1.0004–1.0010: the step angle's zigzag, on shorter files
           "radial_double_wall_um"},  # 7.25 µm against 6.62–7.08 µm, 2 % above the top of the range
    "LW": {"file_step_angle_sd_deg",  # grown 4.5°, table 5.3–7.1°: real latewood slits zigzag more
           "neighbour_file_offset",  # grown 0.25, table 0.30–0.37: equally tall files staggered at random
           "file_tortuosity",  # the same zigzag: 1.0029 against 1.0030–1.0062
           "tangential_wall_tilt_sd_deg",  # cross walls of short cells are kept from tilting far (earlywood reference)
           "radial_wall_tortuosity"},  # short sides bend less (earlywood reference)
}


@pytest.mark.parametrize("tissue", ["EW", "TW", "LW"])
def test_grown_structure_lies_within_the_real_tissue_spread(tissue):
    """Descriptors of grown sections (six seeds of 10 × 10 cells, averaged; three leave the EW file
    step angle's mean 0.1° below the table's narrow range by chance) lie within the
    tracheid table's ring-to-ring range and the micrograph's 90 % bootstrap interval — every one
    for earlywood, the one tissue both references describe; for TW and LW all but the listed
    misses, and the listed misses really miss (so the list stays true)."""
    from dolfdens.tissue.grow import grow_tissue

    values = [descriptors.describe_geometry(grow_tissue(tissue, (10, 10), seed)).to_dict() for seed in range(6)]
    mean = descriptors.Descriptors(**{key: float(np.mean([v[key] for v in values])) if isinstance(values[0][key], float)
                                      else values[0][key] for key in values[0]})
    rows = descriptors.compare(mean, descriptors.TABLE_REFERENCE[tissue], descriptors.IMAGE_REFERENCE)
    outside = {row["name"] for row in rows if row["inside"] is False}
    assert all(row["inside"] is not None for row in rows)
    assert outside == KNOWN_MISSES.get(tissue, set()), "\n".join(descriptors.comparison_lines(rows))

"""3-D pictures of a run (``hatching render``): the meridian half-plane of fields.bp revolved about the z axis.

The deformed shells (the reference mesh of ``results.Fields`` moved by its displacement, the curved 9-node
cells subdivided) are swept about the axis by pyvista's ``extrude_rotate``: the whole body (360°), or a
cut-away (``CUT_ANGLE``) whose two cut faces show the walls and the zona's opening.  The undeformed zona is
drawn faint around them.  Colour: one field of fields.bp (default τ1 over each shell's current Young's
modulus), on a range fixed for the run (its smallest and largest value over every written state), and the
camera is fixed for the run (it frames every written state): pictures of one run at different times
compare.  Lengths in µm (``units.R_i_um``), time in hours (``units.t_i_minutes``), pressure and stresses in
kPa (``units.E_kPa``).  A movie of a run with fewer written states than ``MOVIE_MIN_FRAMES`` gets frames between
them, the fields interpolated linearly in time (:func:`interpolated`).

Rendered off-screen by VTK (EGL or OSMesa; no display needed); needs pyvista (``pip install
'hatching-fenicsx[view]'``).
"""

from __future__ import annotations

import contextlib
import logging
from pathlib import Path

import numpy as np

from . import parameters as P
from . import results
from .results import TAU1_RATIO
from .simulation.field_names import BODY_IDS

log = logging.getLogger(__name__)

#: picture size [pixels], of a movie's frames, a movie's most frames and its fewest (unless fewer are asked for)
WINDOW_SIZE, MOVIE_SIZE, MOVIE_FRAMES, MOVIE_MIN_FRAMES = (1600, 1200), (960, 720), 40, 20
#: segments of the revolved body per full turn
SEGMENTS_PER_TURN = 96
#: the angle [degrees] a cut-away is revolved through: the quarter left out shows the section
CUT_ANGLE = 270.0
#: subdivisions of each curved cell's edges (VTK's nonlinear subdivision level)
SUBDIVISION = 3
#: the camera's direction from the body [degrees]: the azimuth of the middle of the cut-away's missing
#: quarter (-45: between the x and the -y axis) and an elevation above the equator
CAMERA_AZIMUTH, CAMERA_ELEVATION = -45.0, 22.0
#: where the body goes in the picture (fractions of its width and height): the scalar bar is on the right
BODY_AREA = ((0.03, 0.80), (0.07, 0.91))
#: where the scale bar (one R_i) ends (fractions of the picture's width and height)
SCALE_BAR_END = (0.95, 0.10)
#: about this many steps between the colour bar's labels; a smallest value above -UNDERSHOOT of the range is 0
COLOUR_INTERVALS, UNDERSHOOT = 5, 0.05
#: colour map of the field, the share of unshaded colour (so that the far side keeps it), the look of the
#: undeformed zona
AMBIENT = 0.3
COLOUR_MAP = "viridis"
REFERENCE_COLOUR, REFERENCE_OPACITY = "#7f8a94", 0.25
#: the scalar bar's title of each field (lengths converted to µm, the stresses of ``STRESS_FIELDS`` to kPa)
FIELD_LABELS = {TAU1_RATIO: "τ1 / E", "tau1": "τ1 [kPa]", "tau_rr": "τ_rr [kPa]", "tau_zz": "τ_zz [kPa]",
                "tau_thetatheta": "τ_θθ [kPa]", "tau_rz": "τ_rz [kPa]", "eps1": "ε1 (log strain)",
                "stiffened": "stiffened", "body": "body (0 blastocyst, 1 zona)",
                "contact_pressure": "contact pressure [kPa]", "displacement": "displacement [µm]"}
#: the arrays of fields.bp in units of E_i^a, drawn in kPa
STRESS_FIELDS = ("tau1", "tau_rr", "tau_zz", "tau_thetatheta", "tau_rz", "contact_pressure")
#: what the default colour means, under the picture
TAU1_RATIO_NOTE = "τ1 / E: the largest principal Kirchhoff stress over the shell's current Young's modulus"
#: VTK's cell type of the written 9-node Lagrange quadrilaterals
VTK_LAGRANGE_QUADRILATERAL = 70


def _font() -> str:
    """A TrueType font with Greek letters and µ (matplotlib's DejaVu Sans): VTK's own fonts have none."""
    import matplotlib

    return str(Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf")


def _colours(values: np.ndarray, field: str, units: P.Units) -> np.ndarray:
    """The colour values of the array ``values`` of ``field`` (of one state or a series): the array, a stress
    in kPa, or the displacement's magnitude in µm."""
    if field == "displacement":
        return np.linalg.norm(values, axis=-1) * units.R_i_um
    return P.kilopascals(values, units) if field in STRESS_FIELDS else values


def _revolved(points_rz: np.ndarray, cells: np.ndarray, angle: float, scalars: np.ndarray | None = None):
    """The meridian cells (points (r, z), already in µm) swept about the z axis through ``angle`` degrees:
    their boundary as a surface of revolution, and with ``angle`` < 360 the cut faces at both ends."""
    import pyvista as pv

    xyz = np.column_stack([points_rz[:, 0], np.zeros(len(points_rz)), points_rz[:, 1]])
    grid = pv.UnstructuredGrid(np.column_stack([np.full(len(cells), cells.shape[1]), cells]).ravel(),
                               np.full(len(cells), VTK_LAGRANGE_QUADRILATERAL, dtype=np.uint8), xyz)
    if scalars is not None:
        grid.point_data["values"] = scalars
    section = grid.extract_surface(nonlinear_subdivision=SUBDIVISION, algorithm="dataset_surface").clean()
    segments = max(4, round(SEGMENTS_PER_TURN * angle / 360.0))
    body = section.extrude_rotate(resolution=segments, angle=angle, capping=angle < 360.0)
    return body, section


def _camera(run: results.Run, um: float, window_size: tuple[int, int]) -> dict:
    """A camera fixed for the run: from ``CAMERA_AZIMUTH``/``CAMERA_ELEVATION``, a parallel projection that
    fits the body's largest extent over every written state into ``BODY_AREA`` of the picture.  Returns the
    position, focal point and up vector, ``right`` (the screen's x direction), ``scale`` (half the picture's
    height in µm) and the picture's aspect ratio."""
    times, u = run.field_series("displacement")
    reference = run.fields(time=float(times[0])).points
    rho, z = ((reference[None] + u).reshape(-1, 2) * um).T
    a, e = np.radians(CAMERA_AZIMUTH), np.radians(CAMERA_ELEVATION)
    direction = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    up = np.array([0.0, 0.0, 1.0]) - direction * direction[2]
    up /= np.linalg.norm(up)
    right = np.cross(up, direction)  # horizontal
    # a point's circle of revolution (radius rho at height z) seen from the camera: across within +-rho,
    # along within z up_z +- rho |up_xy|
    tilt = np.hypot(up[0], up[1])
    along_low, along_high = (z * up[2] - rho * tilt).min(), (z * up[2] + rho * tilt).max()
    half_width, half_height = rho.max(), 0.5 * (along_high - along_low)
    centre = up * 0.5 * (along_low + along_high)  # on the axis, in the middle of the body's height on screen
    aspect = window_size[0] / window_size[1]
    (x0, x1), (y0, y1) = BODY_AREA
    scale = max(half_height / (y1 - y0), half_width / ((x1 - x0) * aspect))  # half the picture's height [µm]
    focal = centre - right * (x0 + x1 - 1.0) * scale * aspect - up * (y0 + y1 - 1.0) * scale
    return {"position": focal + direction * 10.0 * (half_width + half_height), "focal": focal, "up": up,
            "right": right, "scale": scale, "aspect": aspect}


def _on_screen(camera: dict, x: float, y: float) -> np.ndarray:
    """The point in the focal plane seen at (``x``, ``y``), fractions of the picture's width and height."""
    s = camera["scale"]
    return (camera["focal"] + camera["right"] * (2 * x - 1) * s * camera["aspect"]
            + camera["up"] * (2 * y - 1) * s)


def colour_range(run: results.Run, field: str) -> tuple[float, float, float]:
    """The colour range of ``field`` for every picture of ``run`` and its label step: from its smallest value
    (0 if that is above -``UNDERSHOOT`` of the range: the projection's undershoot of a value >= 0) to its
    largest over the written states, both widened to a whole number of round steps (1, 2, 2.5, 5 x 10^k,
    about ``COLOUR_INTERVALS`` of them).  Units of the field, stresses in kPa; the displacement's magnitude in
    µm."""
    values = _colours(run.field_series(field)[1], field, run.params.units)
    low, high = min(0.0, float(values.min())), float(values.max())
    if high <= low:
        return low, low + 1.0, 0.2
    if -low < UNDERSHOOT * (high - low):
        low = 0.0
    raw = (high - low) / COLOUR_INTERVALS
    magnitude = 10.0 ** np.floor(np.log10(raw))
    step = min(m * magnitude for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * magnitude >= raw * (1 - 1e-9))
    return (float(f"{np.floor(low / step + 1e-9) * step:.12g}"), float(f"{np.ceil(high / step - 1e-9) * step:.12g}"),
            float(step))


@contextlib.contextmanager
def _vtk_quiet():
    """VTK's warnings off (its 'bad X server connection' before it falls back to EGL/OSMesa), then back."""
    from vtkmodules.vtkCommonCore import vtkObject

    shown = vtkObject.GetGlobalWarningDisplay()
    vtkObject.GlobalWarningDisplayOff()
    try:
        yield
    finally:
        vtkObject.SetGlobalWarningDisplay(shown)


def _title(run: results.Run, time: float) -> str:
    """Case, scheme, time in hours, pressure in kPa and E_i^a, V/V0 at ``time`` [t_i]."""
    row, units = run.at(time), run.params.units
    case = run.summary.get("case", run.params.name)
    scheme = run.summary.get("scheme", run.params.run.scheme)
    return (f"{case} [{scheme}]   t = {run.hours(time):.2f} h   "
            f"p = {P.kilopascals(row['pressure'], units):.3g} kPa ({row['pressure']:.4f} E_i^a)   "
            f"V/V0 = {row['volume_ratio']:.2f}")


def _checked_run(run_dir, field: str) -> results.Run:
    """The run folder, refused (ParameterError, one line) if ``field`` is not among its fields."""
    run = results.open(run_dir)
    if field not in run.field_names():
        raise P.ParameterError(f"render --field {field}: not in {run.folder}'s fields (" +
                               ", ".join(run.field_names()) + ")")
    return run


def _picture_file(out, default: Path, suffix: str) -> Path:
    """``out`` (default ``default``), refused unless it ends in ``suffix``."""
    out = Path(out) if out is not None else default
    if out.suffix.lower() != suffix:
        raise P.ParameterError(f"render --out {out}: give a file ending in {suffix}")
    return out


def render(run_dir, time: float | None = None, volume: float | None = None, out=None, field: str = TAU1_RATIO,
           cut: bool = False, window_size: tuple[int, int] = WINDOW_SIZE) -> Path:
    """Draw the run in ``run_dir`` at the written state nearest to ``time`` [t_i], or to where V/V0 first
    reaches ``volume``, or the last state (both None), into the PNG ``out`` (default RUN/render.png or
    render_cut.png); ``field``: an array of fields.bp or ``tau1_ratio``; ``cut``: a cut-away instead of the
    whole body.  ParameterError (one line) for a folder, field, time or file name that does not fit."""
    run = _checked_run(run_dir, field)
    out = _picture_file(out, run.folder / ("render_cut.png" if cut else "render.png"), ".png")
    fields = run.fields(time=time, volume=volume)
    _Scene(run, field, cut, window_size).draw(fields, out)
    return out


def movie(run_dir, out=None, field: str = TAU1_RATIO, cut: bool = False, frames: int = MOVIE_FRAMES,
          window_size: tuple[int, int] = MOVIE_SIZE, seconds_per_frame: float = 0.4) -> Path:
    """An animated GIF ``out`` (default RUN/render.gif or render_cut.gif) of the run's written states, at most
    ``frames`` of them evenly spread (the first and the last among them), each drawn as :func:`render` does,
    with the run's one camera and colour range.  A run with fewer written states than ``frames`` and than
    ``MOVIE_MIN_FRAMES`` gets that many frames evenly spread in time between the first and the last state, the
    fields in between interpolated linearly (:func:`interpolated`)."""
    import tempfile

    from .simulation.pictures import write_gif

    if frames < 2:
        raise P.ParameterError(f"render --frames {frames}: a movie needs at least 2")
    run = _checked_run(run_dir, field)
    out = _picture_file(out, run.folder / ("render_cut.gif" if cut else "render.gif"), ".gif")
    times = run.field_times
    wanted = min(frames, MOVIE_MIN_FRAMES)
    if len(times) >= wanted:
        picked = times[np.unique(np.round(np.linspace(0, len(times) - 1, min(frames, len(times)))).astype(int))]
    else:
        log.info("%s holds %d written states: %d frames, the fields between them interpolated in time",
                 run.folder, len(times), wanted)
        picked = np.linspace(times[0], times[-1], wanted)
    scene = _Scene(run, field, cut, window_size)
    with tempfile.TemporaryDirectory(prefix="hatching-render-") as scratch:
        paths = [scene.draw(interpolated(run, float(t)), Path(scratch) / f"frame_{k:04d}.png")
                 for k, t in enumerate(picked)]
        write_gif(paths, out, seconds_per_frame)
    return out


def interpolated(run: results.Run, time: float) -> results.Fields:
    """The fields at ``time`` [t_i] within the written states: a written state's own, or between the two written
    states around it each array interpolated linearly in time (a movie's frame, not a computed state)."""
    times = run.field_times
    later = min(int(np.searchsorted(times, time)), len(times) - 1)  # the first written state at or after it
    if later == 0 or times[later] <= time:
        return run.fields(time=float(times[later]))
    before, after = run.fields(time=float(times[later - 1])), run.fields(time=float(times[later]))
    w = (time - before.time) / (after.time - before.time)
    arrays = {name: (1 - w) * values + w * after.arrays[name] for name, values in before.arrays.items()}
    return results.Fields(time, before.points, before.cells, arrays)


class _Scene:
    """What every picture of one run shares: the field, whole or cut away, the colour range and the camera."""

    def __init__(self, run: results.Run, field: str, cut: bool, window_size: tuple[int, int]):
        self.run, self.field, self.cut, self.window_size = run, field, cut, tuple(window_size)
        self.um = run.params.units.R_i_um
        self.angle = CUT_ANGLE if cut else 360.0
        self.font = _font()
        self.scale = colour_range(run, field)
        self.camera = _camera(run, self.um, self.window_size)
        self.zoom = self.window_size[1] / WINDOW_SIZE[1]  #: text and lines grow with the picture

    def draw(self, fields: results.Fields, out: Path) -> Path:
        """The picture of ``fields`` (a state of this run) into the PNG ``out``."""
        import pyvista as pv

        camera, zoom = self.camera, self.zoom
        with _vtk_quiet():
            plotter = pv.Plotter(off_screen=True, window_size=list(self.window_size))
            plotter.set_background("white")
            plotter.enable_depth_peeling()
            _add_shells(plotter, fields, self.field, self.scale, self.run.params.units, self.angle, self.font, zoom)
            plotter.add_text(_title(self.run, fields.time), position="upper_edge", font_size=round(14 * zoom),
                             color="black", font_file=self.font)
            note = "\n".join([*([TAU1_RATIO_NOTE] if self.field == TAU1_RATIO else []),
                               f"grey: the undeformed zona{', cut away: a quarter' if self.cut else ''}; "
                               f"lengths: R_i = {self.um:g} µm (units.R_i_um)"])
            plotter.add_text(note, position="lower_left", font_size=round(11 * zoom), color="#404040",
                             font_file=self.font)
            _scale_bar(plotter, camera, self.um, self.font, zoom)
            plotter.camera.position = camera["position"]
            plotter.camera.focal_point = camera["focal"]
            plotter.camera.up = camera["up"]
            plotter.enable_parallel_projection()
            plotter.camera.parallel_scale = camera["scale"]
            plotter.renderer.ResetCameraClippingRange()
            out.parent.mkdir(parents=True, exist_ok=True)
            plotter.screenshot(str(out))
            plotter.close()
        log.debug("rendered %s at t = %g t_i (%s, %s)", out, fields.time, self.field,
                  "cut-away" if self.cut else "whole body")
        return out


def _add_shells(plotter, fields: results.Fields, field: str, scale: tuple[float, float, float], units: P.Units,
                angle: float, font: str, zoom: float) -> None:
    """The deformed shells revolved through ``angle`` degrees, coloured by ``field`` on ``scale`` (low, high,
    label step) with its scalar bar; the undeformed zona faint; on a cut-away's faces the sections' outlines
    (text and lines ``zoom`` times their size in a picture of ``WINDOW_SIZE``)."""
    from vtkmodules.vtkCommonCore import VTK_FONT_FILE

    low, high, step = scale
    um = units.R_i_um
    label = FIELD_LABELS.get(field, field)
    decimals = len(f"{step:.10f}".rstrip("0").partition(".")[2])  # the step's own decimals: labels print exactly
    body, section = _revolved(fields.current_points * um, fields.cells, angle,
                              _colours(fields.arrays[field], field, units))
    plotter.add_mesh(body, scalars="values", cmap=COLOUR_MAP, clim=(low, high), smooth_shading=True,
                     split_sharp_edges=True, ambient=AMBIENT, specular=0.2, specular_power=20,
                     scalar_bar_args=dict(title=label, n_labels=round((high - low) / step) + 1,
                                          fmt=f"%.{decimals}f", color="black", vertical=True,
                                          position_x=0.84, position_y=0.25, width=0.07, height=0.55))
    bar = plotter.scalar_bars[label]
    for prop, size in ((bar.GetTitleTextProperty(), 26), (bar.GetLabelTextProperty(), 20)):
        prop.SetFontFamily(VTK_FONT_FILE)
        prop.SetFontFile(font)
        prop.SetFontSize(round(size * zoom))
    outlines = [(section, "black")]
    zona = np.isclose(fields.arrays["body"][fields.cells[:, 0]], BODY_IDS["zona"])
    if zona.any():
        reference, reference_section = _revolved(fields.points * um, fields.cells[zona], angle)
        plotter.add_mesh(reference, color=REFERENCE_COLOUR, opacity=REFERENCE_OPACITY, smooth_shading=True)
        outlines.append((reference_section, REFERENCE_COLOUR))
    if angle < 360.0:
        for cells, colour in outlines:
            edges = cells.extract_feature_edges(boundary_edges=True, feature_edges=False, manifold_edges=False,
                                                non_manifold_edges=False)
            for turn in (0.0, angle):
                plotter.add_mesh(edges.rotate_z(turn, inplace=False), color=colour, line_width=max(1, 2 * zoom))


def _scale_bar(plotter, camera: dict, um: float, font: str, zoom: float) -> None:
    """A bar one R_i long (``um`` µm) ending at ``SCALE_BAR_END`` of the picture, facing the camera (exact:
    the projection is parallel), labelled in µm above its middle."""
    x, y = SCALE_BAR_END
    width = um / (2 * camera["scale"] * camera["aspect"])  # of the picture's width
    start = _on_screen(camera, x - width, y)
    plotter.add_lines(np.array([start, start + camera["right"] * um]), color="black", width=max(2, 6 * zoom))
    label = f"{um:g} µm"
    size = plotter.window_size
    plotter.add_text(label, position=(size[0] * (x - width / 2) - 7 * zoom * len(label), size[1] * (y + 0.015)),
                     font_size=round(12 * zoom), color="black", font_file=font)

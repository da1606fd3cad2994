"""``coinvision render OUT_DIR``: synthetic footage of a tossed coin, with its truth.

Writes OUT_DIR/frame_0000.png … (or one video), toss.json and truth.json
(coinvision.synth.footage documents the files). Defaults: a natural toss (docs/conventions.md §5): ψ
= 1.48,
38 rev/s, 600 fps, 100 frames, 320×240, orthographic, the coin ≈ 80 px across, noise σ = 2.
"""

from __future__ import annotations

import argparse
import math
import re
from typing import Any

from coinvision.errors import InputError

_SIZE = re.compile(r"^\s*(\d+)\s*[xX×]\s*(\d+)\s*$")


def _size(text: str) -> tuple[int, int]:
    m = _SIZE.match(text)
    if not m:
        raise argparse.ArgumentTypeError(f"size must be WIDTHxHEIGHT, got {text!r}")
    return int(m.group(1)), int(m.group(2))


def _floats(*counts: int) -> Any:
    def parse(text: str) -> tuple[float, ...]:
        try:
            vals = tuple(float(x) for x in text.split(","))
        except ValueError:
            vals = ()
        if len(vals) not in counts or not all(math.isfinite(v) for v in vals):
            raise argparse.ArgumentTypeError(
                f"expected {' or '.join(map(str, counts))} comma-separated numbers, got {text!r}")
        return vals
    return parse


# Long by design (about 110 lines): one flat list of the render options, in --help's order.
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The render command's options."""
    parser.add_argument("out_dir", metavar="OUT_DIR", help="toss folder to write")
    g = parser.add_argument_group("the toss")
    g.add_argument("--psi", type=float, default=1.48,
                   help="precession angle psi, rad, in [0, pi] (default 1.48)")
    g.add_argument("--rev-s", type=float, default=38.0,
                   help="turn rate of the normal about M, rev/s (default 38)")
    g.add_argument("--m-azimuth", type=float, default=math.degrees(0.5), metavar="DEG",
                   help="azimuth of M about the start normal, degrees (default 28.6; 0 puts M "
                   "in the image plane)")
    g.add_argument("--tilt", type=float, default=0.0, metavar="DEG",
                   help="tilt of the start normal from the vertical, degrees (default 0)")
    g.add_argument("--fps", type=float, default=600.0, help="frames per second (default 600)")
    g.add_argument("--frames", type=int, default=100, help="number of frames (default 100)")
    g.add_argument("--thickness-mm", type=float, default=2.15,
                   help="coin thickness, mm (default 2.15, the US half dollar; 0: a flat disk)")
    g.add_argument("--drift", type=float, default=0.0, metavar="MM_S",
                   help="horizontal speed of the coin across the frame, mm/s (default 0)")
    g.add_argument("--leave-frame", action="store_true",
                   help="the coin drifts sideways and leaves the frame before the clip ends")
    g.add_argument("--catch-time", type=float, default=None, metavar="T",
                   help="flight time from the release to the catch, s (default 0.5); writes "
                   "start_face and landed_face (from the exact motion) to toss.json; the clip "
                   "stays centred on the apex, so it holds the release when "
                   "(frames - 1) / fps >= T")
    g.add_argument("--tails-up", action="store_true", help="start tails up (default heads)")
    g.add_argument("--thrower", default=None, help="the thrower field of toss.json")
    g.add_argument("--session", default=None, help="the session field of toss.json")
    c = parser.add_argument_group("the camera")
    c.add_argument("--size", type=_size, default=(320, 240), metavar="WxH",
                   help="image size (default 320x240)")
    c.add_argument("--projection", choices=("orthographic", "perspective"),
                   default="orthographic", help="camera model (default orthographic)")
    c.add_argument("--scale", type=float, default=None, metavar="S",
                   help="orthographic scale, px/mm (default: the coin is min(W, H)/3 across)")
    c.add_argument("--focal-px", type=float, default=None, metavar="F",
                   help="perspective focal length, px (default: scale x distance)")
    c.add_argument("--distance-mm", type=float, default=500.0, metavar="D",
                   help="camera distance, mm (perspective; default 500)")
    c.add_argument("--pixel-aspect", type=float, default=1.0,
                   help="v scale over u scale (default 1: square pixels)")
    c.add_argument("--roll", type=float, default=0.0, metavar="DEG",
                   help="camera roll, degrees (lab up turned counter-clockwise on screen)")
    c.add_argument("--principal-point", type=_floats(2), default=None, metavar="CX,CY",
                   help="principal point, px (default: the image centre)")
    c.add_argument("--dist-coeffs", type=_floats(4, 5, 8), default=None, metavar="K1,K2,P1,P2,K3",
                   help="OpenCV lens distortion (normalised coordinates of f; default none)")
    c.add_argument("--rolling-shutter-s", type=float, default=0.0, metavar="T",
                   help="rolling-shutter readout, first to last row, s (default 0: global)")
    c.add_argument("--chessboard", type=int, default=0, metavar="N",
                   help="render N calibration chessboard images (board_00.png ...) with this "
                        "camera instead of a toss, and boards.json with their true corners")
    c.add_argument("--board", default="9x6", metavar="COLSxROWS",
                   help="the chessboard's inner corners (default 9x6)")
    c.add_argument("--square-mm", type=float, default=None, metavar="S",
                   help="the chessboard's square, mm (default: the board spans ~55%% of the "
                        "field at the camera distance)")
    r = parser.add_argument_group("the picture")
    r.add_argument("--noise", type=float, default=2.0,
                   help="sensor noise sigma, grey levels (default 2)")
    r.add_argument("--blur", type=float, default=0.0, metavar="FRACTION",
                   help="exposure as a fraction of the frame interval, 0..1 (default 0)")
    r.add_argument("--marker", action="store_true", help="paint the orientation marker")
    r.add_argument("--tails", choices=("black", "painted"), default="black",
                   help="tails face black or painted like heads (default black)")
    r.add_argument("--inner-ratio", type=float, default=0.5,
                   help="painted disk radius over coin radius (default 0.5)")
    r.add_argument("--occluder", action="store_true", help="a hand enters the frame")
    r.add_argument("--background", choices=("flat", "gradient", "textured"), default="flat",
                   help="background (default flat)")
    r.add_argument("--supersample", type=int, default=6, metavar="N",
                   help="N x N anti-aliasing samples on edge pixels (default 6)")
    r.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    s = parser.add_argument_group("the scene (coinvision.synth.scene; all off by default)")
    s.add_argument("--backdrop", choices=("none", "wood", "brick", "desk"), default="none",
                   help="procedural backdrop: wood grain, brick wall, cluttered desk "
                   "(default none: --background)")
    s.add_argument("--shadow", type=float, default=0.0, metavar="DARKENING",
                   help="the coin's cast shadow darkens the backdrop by this fraction (0..1)")
    s.add_argument("--hold-frames", type=int, default=0, metavar="N",
                   help="frames with the coin held by a hand before the release (default 0)")
    s.add_argument("--catch-frames", type=int, default=0, metavar="N",
                   help="frames with the coin caught by the hand after the flight (default 0)")
    s.add_argument("--light", choices=("even", "side", "point"), default="even",
                   help="lamp: even, a side lamp or a point lamp beside the coin")
    s.add_argument("--light-ratio", type=float, default=1.0, metavar="R",
                   help="the coin's bright side over its dark side under --light (default 1)")
    s.add_argument("--light-angle", type=float, default=0.0, metavar="DEG",
                   help="image direction toward the lamp, degrees from +u toward +v")
    s.add_argument("--gloss", type=float, default=0.0, metavar="GREY",
                   help="glossy paint: peak grey of the glare spot (default 0: matte)")
    s.add_argument("--flicker", type=float, default=0.0, metavar="AMPLITUDE",
                   help="relative flicker of the lighting's gain (default 0)")
    s.add_argument("--flicker-hz", type=float, default=100.0,
                   help="flicker frequency, Hz (default 100, mains)")
    s.add_argument("--vignetting", type=float, default=0.0, metavar="FRACTION",
                   help="darkening in the image corners (default 0)")
    s.add_argument("--defocus", type=float, default=0.0, metavar="SIGMA_PX",
                   help="defocus blur, Gaussian sigma in px (default 0)")
    s.add_argument("--disk-grey", type=float, default=235.0, metavar="GREY",
                   help="grey level of the painted disk (default 235; e.g. 130: a white disk "
                   "that reads mid-grey)")
    o = parser.add_argument_group("output")
    o.add_argument("--format", choices=("png", "tiff16", "mp4", "avi", "cine", "mraw"),
                   default="png",
                   help="frames as PNG or 16-bit TIFF files, one mp4/avi video, or one camera "
                   "file: Phantom .cine or Photron .mraw+.cihx, 12-bit packed (default png)")
    o.add_argument("--notes", default="", help="the notes field of toss.json")
    o.add_argument("--force", action="store_true",
                   help="write into an existing non-empty OUT_DIR (old frames are removed)")


def _check(args: argparse.Namespace) -> None:
    def positive(name: str, value: float | None) -> None:
        if value is not None and not (math.isfinite(value) and value > 0):
            raise InputError(f"render: {name} must be positive, got {value!r}")

    if not (math.isfinite(args.psi) and 0.0 <= args.psi <= math.pi):
        raise InputError(f"render: --psi must be in [0, pi], got {args.psi!r}")
    positive("--fps", args.fps)
    if args.format == "mraw" and args.fps != round(args.fps):
        raise InputError(f"render: --format mraw needs an integer --fps, got {args.fps:g}")
    positive("--rev-s", args.rev_s)
    positive("--distance-mm", args.distance_mm)
    positive("--scale", args.scale)
    positive("--focal-px", args.focal_px)
    positive("--pixel-aspect", args.pixel_aspect)
    positive("--catch-time", args.catch_time)
    if args.frames < 1:
        raise InputError(f"render: --frames must be at least 1, got {args.frames}")
    if not (math.isfinite(args.thickness_mm) and args.thickness_mm >= 0):
        raise InputError(f"render: --thickness-mm must be >= 0, got {args.thickness_mm!r}")
    if not (math.isfinite(args.noise) and args.noise >= 0):
        raise InputError(f"render: --noise must be >= 0, got {args.noise!r}")
    if not (math.isfinite(args.blur) and 0.0 <= args.blur <= 1.0):
        raise InputError(f"render: --blur must be in [0, 1], got {args.blur!r}")
    if not 0.0 < args.inner_ratio < 1.0:
        raise InputError(f"render: --inner-ratio must be in (0, 1), got {args.inner_ratio!r}")
    if not 1 <= args.supersample <= 16:
        raise InputError(f"render: --supersample must be in 1..16, got {args.supersample}")
    w, h = args.size
    if w < 8 or h < 8:
        raise InputError(f"render: --size {w}x{h} is too small")


def build_params(args: argparse.Namespace) -> tuple[Any, Any, Any]:
    """(TossParams, CameraParams, RenderParams) from parsed arguments (validated first).

    Raises
    ------
    InputError
        An argument is out of range, or the image cannot hold the coin's flight.
    """
    from coinvision.physics.coin import US_HALF_DOLLAR, Coin
    from coinvision.synth.camera import CameraParams
    from coinvision.synth.render import RenderParams, frames_in_view, leaving_toss
    from coinvision.synth.simulate import TossParams

    _check(args)
    w, h = args.size
    coin = Coin(US_HALF_DOLLAR.radius_mm, args.thickness_mm, US_HALF_DOLLAR.mass_g)
    scale = args.scale if args.scale is not None else min(w, h) / 3.0 / (2 * coin.radius_mm)
    try:
        toss = TossParams(psi=args.psi, rev_s=args.rev_s, m_azimuth=math.radians(args.m_azimuth),
                          start_tilt=math.radians(args.tilt), fps=args.fps,
                          n_frames=args.frames, velocity_mm_s=(args.drift, 0.0, 0.0), coin=coin,
                          flight_time=args.catch_time or 0.5, heads_up=not args.tails_up)
        camera = CameraParams(width=w, height=h, projection=args.projection,
                              scale_px_per_mm=scale, focal_px=args.focal_px,
                              distance_mm=args.distance_mm, pixel_aspect=args.pixel_aspect,
                              roll=math.radians(args.roll), principal_point=args.principal_point,
                              dist_coeffs=args.dist_coeffs,
                              rolling_shutter_readout_s=args.rolling_shutter_s)
        render = RenderParams(inner_disk_ratio=args.inner_ratio, marker=args.marker,
                              tails=args.tails, background=args.background,
                              noise_sigma=args.noise, blur=args.blur,
                              supersample=args.supersample, occluder=args.occluder,
                              inner_grey=args.disk_grey,
                              bit_depth=16 if args.format in ("tiff16", "cine", "mraw") else 8)
    except ValueError as exc:
        raise InputError(f"render: {exc}") from None
    if camera.perspective and args.distance_mm < 4 * coin.radius_mm:
        raise InputError(f"render: --distance-mm {args.distance_mm:g} is too close for the coin "
                         f"(at least {4 * coin.radius_mm:g} mm)")
    px_across = 2 * coin.radius_mm * camera.px_per_mm_at(camera.target)
    if px_across >= min(w, h):
        raise InputError(f"render: --size {w}x{h} cannot hold the coin "
                         f"({px_across:.0f} px across); use a larger size or a smaller --scale")
    if args.leave_frame:
        toss = leaving_toss(toss, camera)
    elif not frames_in_view(toss, camera).all():
        raise InputError(f"render: --size {w}x{h} cannot hold the coin's flight "
                         f"({px_across:.0f} px across); use a larger size, a smaller --scale, "
                         "fewer --frames, or --leave-frame")
    return toss, camera, render


def build_scene(args: argparse.Namespace) -> Any:
    """The :class:`~coinvision.synth.scene.SceneParams` of parsed arguments, or None when
    every scene option is off (the plain renderer is used then)."""
    from coinvision.synth.scene import SceneParams

    try:
        scene = SceneParams(
            backdrop=args.backdrop, shadow=args.shadow, hold_frames=args.hold_frames,
            catch_frames=args.catch_frames, light=args.light, light_ratio=args.light_ratio,
            light_angle=math.radians(args.light_angle), gloss=args.gloss,
            flicker=args.flicker, flicker_hz=args.flicker_hz, vignetting=args.vignetting,
            defocus_px=args.defocus)
    except ValueError as exc:
        raise InputError(f"render: {exc}") from None
    return None if scene == SceneParams() else scene


def run(args: argparse.Namespace) -> int:
    """Render and write the toss; print one line saying what was written."""
    from dataclasses import replace

    from coinvision.synth.footage import prepare_out_dir, toss_meta, write_toss
    from coinvision.synth.outcome import toss_outcome
    from coinvision.synth.render import render_toss
    from coinvision.synth.simulate import simulate

    toss, camera, render = build_params(args)
    scene = build_scene(args)
    out = prepare_out_dir(args.out_dir, force=args.force)
    if args.chessboard:
        from coinvision.synth.chessboard import write_boards
        write_boards(out, camera, args.chessboard, board=args.board, square_mm=args.square_mm,
                     noise_sigma=args.noise, seed=args.seed)
        if not getattr(args, "quiet", False):
            print(f"wrote {args.chessboard} {args.board} chessboard images to {out}; "
                  "boards.json holds the camera and the true corners")
        return 0
    try:
        if scene is None:
            frames, truth = render_toss(toss, camera, render, seed=args.seed)
        else:
            from coinvision.synth.scene import render_scene
            frames, truth = render_scene(toss, camera, render, scene, seed=args.seed)
    except ValueError as exc:
        raise InputError(f"render: {exc}") from None
    meta = replace(toss_meta(truth, notes=args.notes), thrower=args.thrower,
                   session=args.session)
    if args.catch_time is not None:
        outcome = toss_outcome(simulate(toss), toss.flight_time)
        truth["outcome"] = outcome.to_dict()
        meta = replace(meta, start_face=outcome.start_face, landed_face=outcome.landed_face)
    files = write_toss(out, frames, truth, meta, fmt=args.format)
    if not getattr(args, "quiet", False):
        m = truth["motion"]
        print(f"wrote {len(frames)} frames ({args.format}) to {out}: psi={m['psi']:.4f} rad, "
              f"{m['omega_n_rev_s']:.1f} rev/s, {truth['fps']:g} fps, "
              f"{camera.width}x{camera.height} {camera.projection}; "
              f"{files[-1].name} holds the truth")
    return 0

"""Top-down pygame drawing of the roundabout and its cars, off-screen or in a window.

The picture follows the paper's Fig. 1(a): car_0 (the ego) a blue box, car_1 (the opponent) a
red one (further cars of an N-car encounter in the other colours of CAR_COLOURS, each named in the
panel; beyond eight cars the colours repeat), a double line across each car's front end, each car's
c-zone as a dashed box around it;
blue arrows give the direction of travel on the entry and exit lanes, orange ones the
counter-clockwise circulation on the ring. Off-road area is grass, the roadway asphalt with
white edge lines, a solid white marking between the entry and exit lane of every arm (the marking
φ5 watches) and a dashed give-way line where each entry lane meets the ring.

World to pixel: the map spans ±``model.road.arm_end`` metres in x and y around the roundabout's
centre, scaled to fit the frame; x grows to the right and y upwards (pixel rows grow downwards).

The static road is drawn once (supersampled for smooth edges) into a background surface; a frame
blits it and draws only the cars, their trails and the text, about 0.3 ms at 600×600.
Optionally a frame also shows belief bars (an adaptive car's P2, one bar per opponent it holds a
belief about, bottom left) and an outcome banner (a band across the bottom), both from arguments
of :meth:`RoundaboutRenderer.draw`.

Continuous traffic (:meth:`RoundaboutRenderer.draw_traffic`) draws the rows of the traffic
arrays: each car in the colour the caller gives it (one per driver type, say) with its number
on its body, a legend panel at the top right, and the cars waiting off the road as "queue n"
beside each arm's entry lane; a row that takes a new car starts a new trail.
"""

from __future__ import annotations

import math
import os
from collections import deque

import numpy as np
from gymnasium.error import DependencyNotInstalled

from .geometry import N_ARMS, ROW_MARKINGS, arm_axes, box_corners
from .names import MAX_ENCOUNTER_CARS, agent_names

RENDER_MODES = ("human", "rgb_array")

#: car_0 blue, car_1 red, as in the paper; then teal, purple, amber, pink, brown, cyan.
CAR_COLOURS = (
    (30, 90, 220),
    (215, 35, 35),
    (0, 160, 150),
    (150, 60, 200),
    (235, 180, 0),
    (230, 90, 170),
    (120, 80, 40),
    (0, 200, 230),
)
assert len(CAR_COLOURS) == MAX_ENCOUNTER_CARS
GRASS = (104, 146, 82)
ISLAND = (86, 128, 68)
KERB = (196, 196, 188)
ASPHALT = (72, 72, 76)
MARKING = (245, 245, 245)
LANE_ARROW = (70, 130, 235)  # the paper's blue entry/exit arrows
RING_ARROW = (240, 150, 40)  # the paper's orange circulation arrows
TEXT = (20, 20, 20)
PANEL = (235, 235, 230)
BAR_EMPTY = (255, 255, 255)
BANNER_SUCCESS = (30, 130, 60)  # the outcome banner: green for a success
BANNER_FAILURE = (175, 30, 30)  # red for any other outcome
BANNER_ALPHA = 215  # opacity of the banner's band, 0..255

#: Car body as a fraction of the c-zone's half length and half width (the c-zone bounds the car).
BODY_FRACTION = (0.88, 0.8)
#: Positions of the two front lines, as fractions of the body's half length from its centre.
FRONT_LINES = (0.45, 0.8)
TRAIL_LENGTH = 20  # positions kept per car
#: Where an arm's "queue n" label sits: this far in from the arm's end along it, and this far out
#: from its axis on the entry lane's side (beyond the lane, on the grass) [m].
QUEUE_LABEL_INSET_M, QUEUE_LABEL_OFFSET_M = 5.0, 7.5
DASH_M, GAP_M = 0.5, 0.35  # c-zone outline dash and gap lengths [m]
SUPERSAMPLE = 2  # the background is drawn at this multiple of the frame size, then smoothed down
EDGE_LINE_INSET_M = 0.4  # edge lines run this far inside the road's boundary [m]
LINE_WIDTH_M = 0.2  # width of the painted lines [m]

# Pixel formats: byte order R, G, B in memory, so a frame is a plain copy of the pixel buffer.
_DEPTH = 24
_RGB_MASKS = (0x0000FF, 0x00FF00, 0xFF0000, 0)


def _import_pygame():
    """pygame, or DependencyNotInstalled with the command that installs it."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError as error:
        raise DependencyNotInstalled(
            "pygame is not installed; rendering needs it: run `pip install pygame`"
        ) from error
    return pygame


def _tint(colour: tuple[int, int, int], towards: tuple[int, int, int], amount: float) -> tuple[int, int, int]:
    """``colour`` moved ``amount`` (0..1) of the way to ``towards``."""
    return tuple(int(round(c + (t - c) * amount)) for c, t in zip(colour, towards))


def _dash_fractions(length: float) -> list[tuple[float, float]]:
    """(start, end) fractions of an edge of ``length`` [m] covered by dashes, pattern centred."""
    period = DASH_M + GAP_M
    count = max(1, int((length + GAP_M) // period))
    used = count * DASH_M + (count - 1) * GAP_M
    start = (length - used) / 2.0
    return [((start + k * period) / length, (start + k * period + DASH_M) / length) for k in range(count)]


class RoundaboutRenderer:
    """Draws frames of the roundabout from the traffic state.

    Args:
        model: the RoundaboutModel (road geometry, zone sizes, ``config.n_cars``) of the environment.
        mode: "rgb_array" (``draw`` returns an H×W×3 uint8 array, no window is opened) or
            "human" (``draw`` shows the frame in a pygame window, ticking at ``fps``, and
            returns None).
        fps: frames per second of the window in "human" mode [1/s].
        size: (width, height) of a frame [px].
        show_szones: also outline each car's s-zone.

    Raises:
        gymnasium.error.DependencyNotInstalled: pygame is missing.
        ValueError: an unknown mode, a non-positive fps or a size below 64 px.
    """

    def __init__(
        self,
        model,
        mode: str = "rgb_array",
        fps: float = 4,
        size: tuple[int, int] = (600, 600),
        show_szones: bool = False,
    ):
        if mode not in RENDER_MODES:
            raise ValueError(f"mode must be one of {list(RENDER_MODES)}, got {mode!r}")
        if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not fps > 0:
            raise ValueError(f"fps must be a positive number of frames per second, got {fps!r}")
        if len(size) != 2 or any(
            isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 64 for s in size
        ):
            raise ValueError(f"size must be (width, height) in whole pixels, each at least 64, got {size!r}")
        self._pygame = pygame = _import_pygame()
        if not pygame.font.get_init():
            pygame.font.init()
        self.model = model
        self.mode = mode
        self.fps = fps
        self.width, self.height = int(size[0]), int(size[1])
        self.show_szones = bool(show_szones)
        self.scale = min(self.width, self.height) / (2.0 * model.road.arm_end)  # [px/m]
        self._font = pygame.font.Font(None, max(14, self.height // 30))
        self._small_font = pygame.font.Font(None, max(12, self.height // 45))  # traffic's car numbers
        self._banner_font = None  # made on first use
        self._background = self._draw_background()
        self._canvas = self._new_surface(self.width, self.height)
        self._window = None
        self._clock = None
        self.agents = agent_names(model.config.n_cars)
        self._trails = [deque(maxlen=TRAIL_LENGTH) for _ in self.agents]
        self._trail_owner = np.full(len(self.agents), -1, dtype=np.int64)  # whose positions a trail holds
        hl, hw, shl, shw = (float(z) for z in model.zones)
        self._body_half = (hl * BODY_FRACTION[0], hw * BODY_FRACTION[1])
        self._czone_half = (hl, hw)
        self._szone_half = (shl, shw)
        self._dashes = self._dash_pattern(hl, hw)
        self._palette = [
            {
                "body": colour,
                "edge": _tint(colour, (0, 0, 0), 0.45),
                "zone": _tint(colour, (255, 255, 255), 0.55),
                "trail": _tint(colour, (255, 255, 255), 0.35),
                "text": _tint(colour, (0, 0, 0), 0.2),
            }
            for colour in CAR_COLOURS
        ]

    # -- coordinates ----------------------------------------------------------------------
    def to_pixels(self, points: np.ndarray, supersample: int = 1) -> np.ndarray:
        """World points (..., 2) [m] to pixel coordinates (..., 2) [px], float, on a frame
        ``supersample`` times the frame's size; y is up in the world, down in pixel rows."""
        points = np.asarray(points, dtype=np.float64)
        out = np.empty_like(points)
        out[..., 0] = (self.width / 2.0 + points[..., 0] * self.scale) * supersample
        out[..., 1] = (self.height / 2.0 - points[..., 1] * self.scale) * supersample
        return out

    def _new_surface(self, width: int, height: int):
        return self._pygame.Surface((width, height), 0, _DEPTH, _RGB_MASKS)

    # -- the static road, drawn once -------------------------------------------------------
    def _draw_background(self):
        """The road, lines and arrows on a surface of the frame's size."""
        from shapely.geometry import box
        from shapely.ops import unary_union

        pygame = self._pygame
        road = self.model.road
        k = SUPERSAMPLE
        scale = self.scale * k  # [px/m] on the supersampled surface
        big = self._new_surface(self.width * k, self.height * k)
        big.fill(GRASS)
        line_px = max(1, round(LINE_WIDTH_M * scale))

        def pixels(coords):
            return self.to_pixels(np.asarray(coords)[:, :2], k).tolist()

        drivable = road.drivable_polygon
        pygame.draw.polygon(big, ASPHALT, pixels(drivable.exterior.coords))
        island = pixels(road.island_polygon.exterior.coords)
        pygame.draw.polygon(big, ISLAND, island)
        pygame.draw.lines(big, KERB, True, island, max(2, round(0.4 * scale)))

        # Edge lines: the road's boundary inset; each arm is extended past the map's edge first,
        # so that no line is drawn across an arm's end.
        e, w = road.arm_end, road.lane_width
        reach = e + 2.0 * EDGE_LINE_INSET_M + 1.0
        extended = unary_union(
            [
                drivable,
                box(e - 1.0, -w, reach, w),
                box(-reach, -w, 1.0 - e, w),
                box(-w, e - 1.0, w, reach),
                box(-w, -reach, w, 1.0 - e),
            ]
        )
        inset = extended.buffer(-EDGE_LINE_INSET_M, quad_segs=32)
        for part in getattr(inset, "geoms", [inset]):  # a Polygon, or a MultiPolygon if a neck closes
            for ring in [part.exterior, *part.interiors]:
                pygame.draw.lines(big, MARKING, True, pixels(ring.coords), line_px)

        # The solid markings between opposite directions, from the road table that φ5 reads:
        # rows (cx, cy, cos θ, sin θ, half_len, 0) of zero-width boxes along the arms' axes.
        for row in road.table[ROW_MARKINGS : ROW_MARKINGS + N_ARMS]:
            centre, along = row[:2], row[2:4] * row[4]
            pygame.draw.line(big, MARKING, *pixels([centre - along, centre + along]), line_px)

        r_i, r_o = road.island_radius, road.outer_radius
        arm_mid = (r_o + e) / 2.0
        for arm in range(N_ARMS):
            u, n = arm_axes(arm)
            # Give-way line across the entry lane where it meets the ring.
            for f0, f1 in _dash_fractions(w - EDGE_LINE_INSET_M):
                a = r_o * u + n * f0 * (w - EDGE_LINE_INSET_M)
                b = r_o * u + n * f1 * (w - EDGE_LINE_INSET_M)
                pygame.draw.line(big, MARKING, *pixels([a, b]), line_px)
            self._draw_arrow(big, arm_mid * u + n * w / 2.0, -u, LANE_ARROW)  # entry: inwards
            self._draw_arrow(big, arm_mid * u - n * w / 2.0, u, LANE_ARROW)  # exit: outwards
            angle = (arm + 0.5) * math.pi / 2.0  # between two arms on the ring, counter-clockwise
            radial = np.array([math.cos(angle), math.sin(angle)])
            self._draw_arrow(big, (r_i + r_o) / 2.0 * radial, np.array([-radial[1], radial[0]]), RING_ARROW)
        return pygame.transform.smoothscale(big, (self.width, self.height))

    def _draw_arrow(self, surface, centre: np.ndarray, direction: np.ndarray, colour) -> None:
        """A filled arrow 3 m long at ``centre`` [m] pointing along the unit vector ``direction``."""
        # Outline in arrow coordinates (along, across) [m], tip at +1.5 m.
        shape = np.array(
            [(1.5, 0.0), (0.3, 0.8), (0.3, 0.3), (-1.5, 0.3), (-1.5, -0.3), (0.3, -0.3), (0.3, -0.8)]
        )
        normal = np.array([-direction[1], direction[0]])
        world = centre + shape[:, :1] * direction + shape[:, 1:] * normal
        self._pygame.draw.polygon(surface, colour, self.to_pixels(world, SUPERSAMPLE).tolist())

    def _dash_pattern(
        self, half_len: float, half_wid: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The c-zone's dashed outline: for every dash, the corner indices (i, j) of its edge in
        ``box_corners`` order and its start and end fractions along that edge."""
        lengths = (2 * half_wid, 2 * half_len, 2 * half_wid, 2 * half_len)  # front, left, rear, right
        first, second, start, end = [], [], [], []
        for i, length in enumerate(lengths):
            for f0, f1 in _dash_fractions(length):
                first.append(i)
                second.append((i + 1) % 4)
                start.append(f0)
                end.append(f1)
        return np.array(first), np.array(second), np.array(start)[:, None], np.array(end)[:, None]

    # -- frames ---------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the trails (call at the start of an episode)."""
        for trail in self._trails:
            trail.clear()
        self._trail_owner[:] = -1

    def _check_cars(self, poses, active) -> tuple[np.ndarray, np.ndarray]:
        """``poses`` as float64 (N, 4) and ``active`` as bool (N,), N the rows of the model's
        ``config.n_cars``, or a ValueError naming the shape wanted."""
        n_cars = len(self.agents)
        poses = np.asarray(poses, dtype=np.float64)
        active = np.asarray(active, dtype=bool)
        if poses.shape != (n_cars, 4):
            raise ValueError(
                f"poses must have shape ({n_cars}, 4) as (x, y, heading, speed) per car, got {poses.shape}"
            )
        if active.shape != (n_cars,):
            raise ValueError(f"active must have shape ({n_cars},), got {active.shape}")
        return poses, active

    def draw(
        self,
        poses: np.ndarray,
        active: np.ndarray,
        time_s: float,
        labels: dict | None = None,
        beliefs: dict | None = None,
        banner: str | None = None,
    ):
        """Draw one frame.

        Args:
            poses: float64 (N, 4), (x [m], y [m], heading [rad], speed [m/s]) of car_0 .. car_{N-1}
                (N = the model's ``config.n_cars``).
            active: bool (N,), which cars are on the road; the others are not drawn.
            time_s: the simulated time shown in the corner [s].
            labels: optional {agent name: text}, an extra line shown after that car's name
                (for instance its policy and last action).
            beliefs: optional {agent name: P2}, a belief in [0, 1] held by that car (the adaptive
                controller's probability that the other car is type-2), drawn as a bar in the
                car's colour at the bottom left, with a tick at 0.5; or {agent name: {opponent
                name: P2}}, a belief per opponent, one bar each ("car_0 on car_2 P2 0.62") in
                the opponent's colour.
            banner: optional text (an episode outcome) drawn large on a band across the bottom
                of the frame; green when it starts with "success", red otherwise.

        Returns:
            "rgb_array": the frame, uint8 (height, width, 3). "human": None (the window shows it).
        """
        agents = self.agents
        n_cars = len(agents)
        poses, active = self._check_cars(poses, active)
        labels = {} if labels is None else labels
        unknown = set(labels) - set(agents)
        if unknown:
            raise ValueError(f"labels has unknown agent(s) {sorted(unknown)}; agents are {list(agents)}")
        bars = self._belief_bars({} if beliefs is None else beliefs)
        self._check_banner(banner)

        canvas = self._canvas
        canvas.blit(self._background, (0, 0))
        cars = np.arange(n_cars)
        numbers = [str(k) for k in cars] if n_cars > 2 else None
        self._draw_cars(canvas, poses, active, cars, cars, numbers, self._font)
        lines = [(f"t = {time_s:.2f} s", TEXT)]
        for i, agent in enumerate(agents):
            text = agent if agent not in labels else f"{agent}  {labels[agent]}"
            if not active[i]:
                text += "  (finished)"
            lines.append((text, self._colour(i)["text"]))
        self._draw_panel(canvas, lines)
        return self._finish(canvas, banner, bars)

    def draw_traffic(
        self,
        poses: np.ndarray,
        active: np.ndarray,
        time_s: float,
        colours: np.ndarray,
        numbers: np.ndarray,
        legend=(),
        queues=None,
        banner: str | None = None,
    ):
        """Draw one frame of continuous traffic: the rows of the traffic arrays.

        Args:
            poses: float64 (C, 4), (x [m], y [m], heading [rad], speed [m/s]) of each row (C =
                the model's ``config.n_cars``).
            active: bool (C,), which rows hold a car on the road; the others are not drawn.
            time_s: the simulated time shown in the legend panel [s].
            colours: int (C,), each row's colour: CAR_COLOURS[colours[row] % 8].
            numbers: int (C,), the number drawn on each car's body (its vehicle); a row whose
                number changes starts a new trail (a new car took it).
            legend: lines under the time in the panel at the top right, each (colour, text):
                ``colour`` an index of CAR_COLOURS as in ``colours`` (None: black).
            queues: optional four counts, the cars waiting off the road on the east, north, west and
                south arms, each drawn as "queue n" beside its arm's entry lane.
            banner: optional text drawn large on a band across the bottom (as in :meth:`draw`).

        Returns:
            "rgb_array": the frame, uint8 (height, width, 3). "human": None (the window shows it).
        """
        poses, active = self._check_cars(poses, active)
        colours = self._check_rows(colours, "colours")
        numbers = self._check_rows(numbers, "numbers")
        lines = [(f"t = {time_s:.2f} s", TEXT)]
        for entry in legend:
            if not (isinstance(entry, tuple) and len(entry) == 2 and isinstance(entry[1], str)):
                raise ValueError(f"legend lines must be (colour index or None, text), got {entry!r}")
            colour, text = entry
            lines.append((text, TEXT if colour is None else self._colour(int(colour))["text"]))
        if queues is not None:
            queues = np.asarray(queues)
            if queues.shape != (N_ARMS,) or not np.issubdtype(queues.dtype, np.integer) or (queues < 0).any():
                raise ValueError(
                    f"queues must be {N_ARMS} counts >= 0 (east, north, west, south), got {queues!r}"
                )
        self._check_banner(banner)

        canvas = self._canvas
        canvas.blit(self._background, (0, 0))
        self._draw_cars(canvas, poses, active, colours, numbers, [str(k) for k in numbers], self._small_font)
        self._draw_panel(canvas, lines, right=True)
        if queues is not None:
            self._draw_queues(canvas, queues)
        return self._finish(canvas, banner, [])

    def _check_rows(self, values, name: str) -> np.ndarray:
        """``values`` as int64 (N,), N the rows, or a ValueError naming ``name``."""
        values = np.asarray(values)
        if values.shape != (len(self.agents),) or not np.issubdtype(values.dtype, np.integer):
            raise ValueError(
                f"{name} must be ints of shape ({len(self.agents)},), one per row, got {values!r}"
            )
        return values.astype(np.int64)

    @staticmethod
    def _check_banner(banner) -> None:
        if banner is not None and not isinstance(banner, str):
            raise TypeError(f"banner must be a string or None, got {type(banner).__name__}")

    def _colour(self, k: int) -> dict:
        """The body, edge, zone, trail and text colours of colour index ``k`` (CAR_COLOURS, cycled)."""
        return self._palette[k % len(self._palette)]

    def _draw_cars(self, canvas, poses, active, colours, owners, numbers, font) -> None:
        """Every active row's trail, then its car in colour ``colours[row]`` with the text
        ``numbers[row]`` on its body (none if ``numbers`` is None); a row's trail starts afresh
        when it is inactive or its owner (``owners[row]``, the car in it) changed."""
        pygame = self._pygame
        for i in range(len(self.agents)):
            trail = self._trails[i]
            if not active[i] or owners[i] != self._trail_owner[i]:
                trail.clear()
                self._trail_owner[i] = owners[i] if active[i] else -1
            if active[i]:
                trail.append(self.to_pixels(poses[i, :2]).tolist())
                if len(trail) > 1:
                    pygame.draw.lines(canvas, self._colour(colours[i])["trail"], False, list(trail), 2)
        for i in np.flatnonzero(active):
            self._draw_car(canvas, poses[i], self._colour(colours[i]))
            if numbers is not None:
                self._draw_car_number(canvas, poses[i], numbers[i], font)

    def _finish(self, canvas, banner: str | None, bars: list):
        """The banner and belief bars on ``canvas``, then the frame (or the window's update)."""
        bottom = self.height
        if banner:
            bottom = self._draw_banner(canvas, banner)
        if bars:
            self._draw_beliefs(canvas, bars, bottom)
        if self.mode == "human":
            self._show(canvas)
            return None
        buffer = np.frombuffer(canvas.get_buffer(), dtype=np.uint8).reshape(self.height, canvas.get_pitch())
        return buffer[:, : self.width * 3].reshape(self.height, self.width, 3).copy()

    def _draw_car(self, canvas, pose: np.ndarray, colours: dict) -> None:
        pygame = self._pygame
        x, y, heading = pose[0], pose[1], pose[2]
        body = self.to_pixels(box_corners(x, y, heading, *self._body_half))
        pygame.draw.polygon(canvas, colours["body"], body.tolist())
        pygame.draw.lines(canvas, colours["edge"], True, body.tolist(), 1)
        # The double line across the front end; corners 0, 1 are front-right, front-left and
        # 3, 2 the rear ones, so a line at fraction f of the half length runs between
        # mix(rear-right, front-right) and mix(rear-left, front-left).
        for f in FRONT_LINES:
            t = (1.0 + f) / 2.0
            right = body[3] + t * (body[0] - body[3])
            left = body[2] + t * (body[1] - body[2])
            pygame.draw.line(canvas, MARKING, right.tolist(), left.tolist(), 2)
        czone = self.to_pixels(box_corners(x, y, heading, *self._czone_half))
        first, second, start, end = self._dashes
        edge = czone[second] - czone[first]
        for a, b in zip((czone[first] + start * edge).tolist(), (czone[first] + end * edge).tolist()):
            pygame.draw.line(canvas, colours["zone"], a, b, 2)
        if self.show_szones:
            szone = self.to_pixels(box_corners(x, y, heading, *self._szone_half))
            pygame.draw.lines(canvas, colours["zone"], True, szone.tolist(), 1)

    def _draw_car_number(self, canvas, pose: np.ndarray, number: str, font) -> None:
        """A car's number in white on its body, so that cars of one colour can be told apart (an
        encounter of more than two cars: car k's k, named car_k in the panel in the same colour;
        traffic: its vehicle's number)."""
        text = font.render(number, True, MARKING)
        x, y = self.to_pixels(pose[:2])
        canvas.blit(text, (round(x - text.get_width() / 2), round(y - text.get_height() / 2)))

    def _draw_panel(self, canvas, lines: list[tuple[str, tuple]], right: bool = False) -> None:
        """Lines of (text, colour) in a panel at the top left (top right with ``right``)."""
        rendered = [self._font.render(text, True, colour) for text, colour in lines]
        pad = 4
        line_height = self._font.get_linesize()
        width = max(surface.get_width() for surface in rendered) + 2 * pad
        left = self.width - width if right else 0
        canvas.fill(PANEL, (left, 0, width, line_height * len(rendered) + 2 * pad))
        for row, surface in enumerate(rendered):
            canvas.blit(surface, (left + pad, pad + row * line_height))

    def _draw_queues(self, canvas, queues: np.ndarray) -> None:
        """ "queue n" beside each arm's entry lane, near the map's edge, on a panel-coloured box."""
        road = self.model.road
        for arm in range(N_ARMS):
            u, n = arm_axes(arm)
            x, y = self.to_pixels((road.arm_end - QUEUE_LABEL_INSET_M) * u + n * QUEUE_LABEL_OFFSET_M)
            text = self._font.render(f"queue {int(queues[arm])}", True, TEXT)
            w, h = text.get_width() + 4, text.get_height() + 2
            left = min(max(round(x - w / 2), 0), self.width - w)
            top = min(max(round(y - h / 2), 0), self.height - h)
            canvas.fill(PANEL, (left, top, w, h))
            canvas.blit(text, (left + 2, top + 1))

    def _belief_bars(self, beliefs: dict) -> list[tuple[str, float, int]]:
        """The bars of ``beliefs`` (see :meth:`draw`) as (text, P2, colour index) in car order, or a
        ValueError naming the bad entry."""
        index = {agent: k for k, agent in enumerate(self.agents)}
        unknown = set(beliefs) - set(index)
        if unknown:
            raise ValueError(
                f"beliefs has unknown agent(s) {sorted(unknown)}; agents are {list(self.agents)}"
            )

        def probability(value, where: str) -> float:
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float, np.floating, np.integer))
                or not 0.0 <= value <= 1.0
            ):
                raise ValueError(f"{where} must be a probability in [0, 1], got {value!r}")
            return float(value)

        bars = []
        for agent in sorted(beliefs, key=index.get):
            value = beliefs[agent]
            if not isinstance(value, dict):
                p2 = probability(value, f"beliefs[{agent!r}]")
                bars.append((f"{agent} P2 {p2:.2f}", p2, index[agent]))
                continue
            for opponent in sorted(value, key=lambda name: index.get(name, -1)):
                if opponent not in index or opponent == agent:
                    raise ValueError(
                        f"beliefs[{agent!r}] has opponent {opponent!r}; opponents are the other agents "
                        f"{[a for a in self.agents if a != agent]}"
                    )
                p2 = probability(value[opponent], f"beliefs[{agent!r}][{opponent!r}]")
                bars.append((f"{agent} on {opponent} P2 {p2:.2f}", p2, index[opponent]))
        return bars

    def _draw_beliefs(self, canvas, bars: list[tuple[str, float, int]], bottom: int) -> None:
        """One bar per (believing car, opponent) at the bottom left, above pixel row ``bottom``:
        its text ("car_0 P2 0.62") and the bar filled to P2 in the colour of car ``colour``."""
        pygame = self._pygame
        pad = 4
        line_height = self._font.get_linesize()
        bar_width = max(40, self.width // 4)
        texts = [self._font.render(text, True, TEXT) for text, _, _ in bars]
        text_width = max(t.get_width() for t in texts)
        width = text_width + bar_width + 3 * pad
        height = len(bars) * line_height + 2 * pad
        top = bottom - height
        canvas.fill(PANEL, (0, top, width, height))
        for row, ((_, value, colour), text) in enumerate(zip(bars, texts)):
            y = top + pad + row * line_height
            canvas.blit(text, (pad, y))
            bar = pygame.Rect(2 * pad + text_width, y + 2, bar_width, max(4, line_height - 4))
            canvas.fill(BAR_EMPTY, bar)
            canvas.fill(self._colour(colour)["body"], (bar.x, bar.y, round(bar.width * value), bar.height))
            pygame.draw.rect(canvas, TEXT, bar, 1)
            middle = bar.x + bar.width // 2
            pygame.draw.line(canvas, TEXT, (middle, bar.y - 2), (middle, bar.bottom + 1), 1)

    def _draw_banner(self, canvas, text: str) -> int:
        """``text`` in white, large, on a translucent band across the bottom of the frame (where a
        collision in the ring stays visible); returns the band's top pixel row."""
        pygame = self._pygame
        if self._banner_font is None:
            self._banner_font = pygame.font.Font(None, max(20, self.height // 12))
        rendered = self._banner_font.render(text, True, MARKING)
        colour = BANNER_SUCCESS if text.lower().startswith("success") else BANNER_FAILURE
        height = rendered.get_height() + 12
        band = self._new_surface(self.width, height)
        band.fill(colour)
        band.set_alpha(BANNER_ALPHA)
        top = self.height - height
        canvas.blit(band, (0, top))
        canvas.blit(rendered, ((self.width - rendered.get_width()) // 2, top + 6))
        return top

    def _show(self, canvas) -> None:
        pygame = self._pygame
        if self._window is None:
            pygame.display.init()
            pygame.display.set_caption("roundabout_env")
            self._window = pygame.display.set_mode((self.width, self.height))
            self._clock = pygame.time.Clock()
        pygame.event.pump()
        self._window.blit(canvas, (0, 0))
        pygame.display.flip()
        self._clock.tick(self.fps)

    def close(self) -> None:
        """Close the window, if one was opened. Fonts stay initialised for other renderers."""
        if self._window is not None:
            self._pygame.display.quit()
            self._window = None
            self._clock = None

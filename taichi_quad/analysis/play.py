"""Watch policies live in a window (pygame): ``python analysis/play.py [policy.pt ...]``.

Keys: space pause / resume; right arrow (or .) one step while paused; r restart on a new course;
l LiDAR fan on / off; p (or tab) next policy, restarted on the same course; q / esc quit.
The first policy given (default: the shipped DRS policy) starts; p cycles through the given ones
(default: every policy in policies/).  A blind policy (trained with its LiDAR zeroed) gets its
LiDAR zeroed here too; the fan still shows what the robot would have seen.  An episode that ends
(success, fall, time limit) shows its outcome for a second, then a new course starts.

Without a display the command stops with a one-line hint to record a video with
``analysis/video.py`` instead.  ``--script`` feeds keys at given frames and ``--max-frames``
stops, for tests and demos: ``SDL_VIDEODRIVER=dummy python analysis/play.py --max-frames 50
--script 10:l,20:p --screenshot shot.png``.
"""
import argparse
import sys
from pathlib import Path

from ..courses import COURSES

ROOT = Path(__file__).resolve().parents[2]
POLICY_DIR = ROOT / "policies"
PRIOR_FIELDS = ("gait_prior", "prior_freq", "prior_duty", "prior_hip_amp", "prior_knee_amp", "prior_residual")
KEYS = {"space": "pause", "right": "step", ".": "step", "r": "restart", "l": "lidar", "p": "policy", "tab": "policy",
        "q": "quit", "escape": "quit"}


def parse_script(text: str) -> dict:
    """'10:l,20:space' -> {10: ['l'], 20: ['space']} (frame numbers from 0)."""
    out = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        frame, sep, key = item.partition(":")
        if not sep or not frame.isdigit() or key not in KEYS:
            raise ValueError(f"--script: expected FRAME:KEY items with KEY in {sorted(KEYS)}, got {item!r}")
        out.setdefault(int(frame), []).append(key)
    return out


class Player:
    """The viewer's state machine (independent of pygame: :meth:`press` takes key names)."""

    def __init__(self, paths, rough: bool, seed: int, size=(800, 450), course: str = ""):
        import taichi_quad as tq
        from taichi_quad.envs.render import Renderer
        from taichi_quad.rl.env import env_kwargs
        from taichi_quad.rl.evaluate import load_policy

        self.policies = []
        for p in paths:
            cfg, model, norm = load_policy(p)
            self.policies.append(dict(name=Path(p).stem, cfg=cfg, model=model, norm=norm, blind=bool(cfg.blind)))
        kw = env_kwargs(self.policies[0]["cfg"])
        kw["config"] = kw["config"].replace(blind=False, curriculum=False)
        if course:
            kw["course"] = course
        # every policy runs on the first one's course; a policy trained on a gait prior acts as a
        # residual on it, so it gets an env with its own prior, and its own reward (which may
        # need the prior; one env per distinct prior and reward)
        envs = {}
        for p in self.policies:
            own = p["cfg"].env_config()
            cfg = kw["config"].replace(reward=own.reward, **{f: getattr(own, f) for f in PRIOR_FIELDS})
            key = (repr(cfg.reward), *(getattr(cfg, f) for f in PRIOR_FIELDS))
            if key not in envs:
                envs[key] = tq.QuadVecEnv(num_envs=1, rough=rough, autoreset_mode="disabled", **dict(kw, config=cfg))
            p["env"] = envs[key]
        self.renderer = Renderer(*size)
        self.lidar_slice = tq.envs.OBS_LAYOUT["lidar"]
        self.index, self.seed, self.paused, self.show_lidar = 0, seed, False, True
        self.outcome, self.hold = "", 0
        self.log = []
        self.restart(new_course=False)

    @property
    def policy(self):
        return self.policies[self.index]

    @property
    def env(self):
        """The env the current policy runs in."""
        return self.policy["env"]

    def restart(self, new_course=True):
        if new_course:
            self.seed += 1
        self.obs, _ = self.env.reset(seed=self.seed)
        self.outcome, self.hold, self.ret = "", 0, 0.0

    def press(self, key: str) -> bool:
        """Apply one key; False to quit."""
        what = KEYS[key]
        if what == "quit":
            return False
        if what == "pause":
            self.paused = not self.paused
            self.log.append("paused" if self.paused else "running")
        elif what == "step" and self.paused:
            self.advance()
            self.log.append("one step")
        elif what == "restart":
            self.restart()
            self.log.append(f"new course (seed {self.seed})")
        elif what == "lidar":
            self.show_lidar = not self.show_lidar
            self.log.append(f"lidar fan {'on' if self.show_lidar else 'off'}")
        elif what == "policy":
            self.index = (self.index + 1) % len(self.policies)
            self.restart(new_course=False)
            self.log.append(f"policy {self.policy['name']}")
        return True

    def advance(self):
        from taichi_quad.rl.evaluate import act

        if self.outcome:  # show the outcome for a second, then a new course
            self.hold += 1
            if self.hold >= 25:
                self.restart()
            return
        o = self.obs.copy()
        if self.policy["blind"]:
            o[:, self.lidar_slice] = 0.0
        p = self.policy
        self.obs, r, term, trunc, info = self.env.step(act(p["model"], p["norm"], o))
        self.ret += float(r[0])
        if term[0] or trunc[0]:
            self.outcome = "success" if info["success"][0] else "fell" if info["fell"][0] else "time limit"
            self.log.append(f"{p['name']}: {self.outcome} at x = {info['x'][0]:.1f} m after {int(info['episode_step'][0])} steps")

    def frame(self):
        st = self.env.state()
        img = self.renderer.render(self.env.course(0), self.env.sim.model, st["q"][0],
                                   st["lidar"][0] if self.show_lidar else None, self.env.config.lidar)
        p = self.policy
        lines = [f"{p['name']}{' (blind)' if p['blind'] else ''}   course seed {self.seed}   step {int(st['episode_step'][0])}"
                 f"   x {st['q'][0, 0]:.1f} m   vx {st['qd'][0, 0]:.1f} m/s   return {self.ret:.0f}",
                 self.outcome.upper() if self.outcome else ("PAUSED" if self.paused else ""),
                 "space pause  -> step  r new course  l lidar  p policy  q quit"]
        return img, lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("policies", nargs="*", help="policy files (default: policies/drs.pt first, then the others in policies/)")
    ap.add_argument("--course", default="", choices=["", *COURSES, "rough", "flat"],
                    help="course preset (default: the first policy's own); 'rough' / 'flat' (older spelling): the "
                         "default course, rough or flat")
    ap.add_argument("--flat", action="store_true", help="flat ground instead of rough")
    ap.add_argument("--seed", type=int, default=0, help="first course seed (r takes the next)")
    ap.add_argument("--size", type=int, nargs=2, default=[800, 450], metavar=("W", "H"))
    ap.add_argument("--fps", type=float, default=25.0, help="frames per second (0: as fast as it runs)")
    ap.add_argument("--script", default="", help="keys at frames, e.g. 10:l,20:space (for tests and demos)")
    ap.add_argument("--max-frames", type=int, default=0, help="stop after this many frames (0: until closed)")
    ap.add_argument("--screenshot", default="", help="save the last frame as this PNG")
    ap.add_argument("--arch", default="cpu", choices=["cpu", "gpu"])
    args = ap.parse_args(argv)
    try:
        script = parse_script(args.script)
    except ValueError as exc:
        ap.error(str(exc))
    paths = [Path(p) for p in args.policies]
    if not paths:
        first = POLICY_DIR / "drs.pt"
        paths = [first] + sorted(p for p in POLICY_DIR.glob("*.pt") if p != first)
    for p in paths:
        if not p.is_file():
            ap.error(f"policy file {p} does not exist")
    from taichi_quad.envs.viewer import ViewerUnavailable, Window

    try:
        win = Window(*args.size, title="taichi_quad: play", fps=args.fps or None)
    except ViewerUnavailable as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    import taichi_quad as tq

    tq.init(args.arch)
    rough = not args.flat and args.course != "flat"
    preset = "default" if args.course in ("rough", "flat") else args.course
    pl = Player(paths, rough, args.seed, tuple(args.size), course=preset)
    pg = win.pg
    names = {pg.K_SPACE: "space", pg.K_RIGHT: "right", pg.K_PERIOD: ".", pg.K_r: "r", pg.K_l: "l", pg.K_p: "p",
             pg.K_TAB: "tab", pg.K_q: "q", pg.K_ESCAPE: "escape"}
    print(f"policies: {', '.join(p['name'] for p in pl.policies)}; keys: space pause, right step, r new course, "
          "l lidar, p policy, q quit", flush=True)
    frame, running, shown = 0, True, 0
    while running and not win.closed:
        keys = [names[e.key] for e in win.events() if e.type == pg.KEYDOWN and e.key in names]
        for key in script.get(frame, []) + keys:
            running = pl.press(key) and running
        if not running:
            break
        if not pl.paused:
            pl.advance()
        img, lines = pl.frame()
        win.show(img, lines)
        for line in pl.log[shown:]:
            print(line, flush=True)
        shown = len(pl.log)
        frame += 1
        if args.max_frames and frame >= args.max_frames:
            break
    if args.screenshot:
        Path(args.screenshot).parent.mkdir(parents=True, exist_ok=True)
        win.save(args.screenshot)
        print(f"screenshot {args.screenshot}")
    win.close()
    print(f"{frame} frames")
    return 0

"""System identification with gradients through the simulator: recover body mass and ground
friction of several robots at once from recorded trajectories.

Each of ``--robots`` envs gets its own true body mass and leg friction.  It stands on slippery
flat ground holding its stance while a horizontal push (``--push`` newtons on the body, more
than friction can hold) makes its feet slide; we record the trajectory (q over ``--substeps``
substeps).  How fast it slides depends on the friction and the mass, how far it sinks into the
penalty contact on the mass.  (On grippy ground the feet stick, the legs pivot, and a sticking
foot carries no information on friction: its gradient is then zero, correctly.)  Starting from the
nominal mass and a wrong friction guess, Adam on log-parameters minimises the mean squared
error between the simulated and the recorded trajectory, with gradients from
:class:`taichi_quad.DiffSimulator` through its PyTorch front end.  All robots are fitted in one
batched rollout per iteration.  The figure shows the loss, the parameters against their true
values, and one robot's trajectory before and after the fit.

    python examples/diff_sysid.py [--iterations 100] [--out examples/diff_sysid.png]
"""
import argparse
import time
from pathlib import Path

import numpy as np

import taichi_quad as tq


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--arch", default="cpu", choices=["cpu", "gpu"])
    ap.add_argument("--robots", type=int, default=4)
    ap.add_argument("--substeps", type=int, default=600, help="rollout length in 1 ms substeps (a multiple of 10)")
    ap.add_argument("--iterations", type=int, default=100)
    ap.add_argument("--lr", type=float, default=0.08, help="initial Adam step on log(mass) and log(friction)")
    ap.add_argument("--lr-decay", type=float, default=0.96, help="learning-rate factor per iteration")
    ap.add_argument("--speed", type=float, default=0.0, help="initial forward speed, m/s")
    ap.add_argument("--push", type=float, default=100.0, help="constant horizontal force on the body, N")
    ap.add_argument("--mu-low", type=float, default=0.15, help="true frictions are drawn from [mu-low, mu-high]: "
                    "slippery ground, where the feet slide (a sticking foot carries no information on friction)")
    ap.add_argument("--mu-high", type=float, default=0.35)
    ap.add_argument("--mu-guess", type=float, default=0.6, help="initial friction estimate")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="examples/diff_sysid.png")
    args = ap.parse_args(argv)
    if args.robots < 1 or args.iterations < 1:
        ap.error("--robots and --iterations must be >= 1")

    import torch

    tq.init(args.arch, fp64=True)
    cfg = tq.ModelConfig()
    n = args.robots
    try:
        dsim = tq.DiffSimulator(n, args.substeps, config=cfg)
    except ValueError as exc:
        ap.error(str(exc))
    rng = np.random.default_rng(args.seed)
    true_mass = cfg.body_mass * rng.uniform(0.7, 1.4, n)
    true_mu = rng.uniform(args.mu_low, args.mu_high, n)
    q0 = np.tile(dsim.sim.model.stance_q(*tq.config.DEFAULT_STANCE, height_above=-0.002, x=0.0), (n, 1))
    qd0 = np.zeros_like(q0)
    qd0[:, 0] = args.speed
    targets = np.broadcast_to(q0[None, :, 3:], (dsim.n_ticks, n, tq.N_JOINTS)).copy()
    dsim.set_body_force(np.tile([args.push, 0.0, 0.0], (n, 1)))

    # the "recording": a rollout with the true parameters
    dsim.set_params(mass=true_mass, friction=true_mu)
    rec = dsim.forward(q0, qd0, targets)
    q_rec = torch.from_numpy(rec["q"])
    slid = rec["q"][-1, :, 0] - rec["q"][0, :, 0]
    print("recorded: body slid " + ", ".join(f"{d:.3f}" for d in slid) + " m in " + f"{args.substeps * cfg.dt:.2f} s")

    # the fit: start from the nominal mass and a wrong friction
    log_m = torch.full((n,), float(np.log(cfg.body_mass)), dtype=torch.float64, requires_grad=True)
    log_mu = torch.full((n,), float(np.log(args.mu_guess)), dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([log_m, log_mu], lr=args.lr)
    sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=args.lr_decay)
    q0_t = torch.from_numpy(q0)
    qd0_t = torch.from_numpy(qd0)
    tg_t = torch.from_numpy(targets)
    scale = torch.tensor([1.0, 1.0, 1.0] + [0.1] * 8, dtype=torch.float64)  # weigh the base more than the joints
    hist = dict(loss=[], mass=[], mu=[])
    q_first = None
    t0 = time.time()
    for it in range(args.iterations):
        opt.zero_grad()
        q, _qd = dsim.rollout(q0_t, qd0_t, tg_t, mass=log_m.exp(), friction=log_mu.exp())
        err = (q - q_rec) * scale
        per_robot = (err ** 2).mean(dim=(0, 2))
        loss = per_robot.sum()
        loss.backward()
        if q_first is None:
            q_first = q.detach().numpy().copy()
        hist["loss"].append(per_robot.detach().numpy().copy())
        hist["mass"].append(log_m.exp().detach().numpy().copy())
        hist["mu"].append(log_mu.exp().detach().numpy().copy())
        opt.step()
        sched.step()
        if it % 10 == 0 or it == args.iterations - 1:
            print(f"iter {it:3d}  loss {loss.item():.3e}  mass {np.round(hist['mass'][-1], 2)}  friction "
                  f"{np.round(hist['mu'][-1], 3)}", flush=True)
    wall = time.time() - t0
    with torch.no_grad():
        q_fit, _ = dsim.rollout(q0_t, qd0_t, tg_t, mass=log_m.exp(), friction=log_mu.exp())
    m_est, mu_est = log_m.exp().detach().numpy(), log_mu.exp().detach().numpy()
    print(f"{args.iterations} iterations (forward + backward of {n} x {args.substeps} substeps each) in {wall:.1f} s")
    for i in range(n):
        print(f"robot {i}: mass {m_est[i]:.3f} (true {true_mass[i]:.3f}, error {100 * (m_est[i] / true_mass[i] - 1):+.2f} %)"
              f"  friction {mu_est[i]:.4f} (true {true_mu[i]:.4f}, error {100 * (mu_est[i] / true_mu[i] - 1):+.2f} %)")
    plot(args.out, hist, true_mass, true_mu, rec["q"], q_first, q_fit.numpy(), cfg.dt)
    print(f"wrote {args.out}")
    return m_est, mu_est, true_mass, true_mu, np.array(hist["loss"])


def plot(path, hist, true_mass, true_mu, q_rec, q_first, q_fit, dt):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    loss = np.array(hist["loss"])
    mass = np.array(hist["mass"])
    mu = np.array(hist["mu"])
    n = loss.shape[1]
    colors = plt.cm.viridis(np.linspace(0.0, 0.85, n))
    fig, ax = plt.subplots(1, 4, figsize=(17, 3.8))
    for i in range(n):
        ax[0].semilogy(loss[:, i], color=colors[i], label=f"robot {i}")
        ax[1].plot(mass[:, i], color=colors[i])
        ax[1].axhline(true_mass[i], color=colors[i], ls="--", lw=0.8)
        ax[2].plot(mu[:, i], color=colors[i])
        ax[2].axhline(true_mu[i], color=colors[i], ls="--", lw=0.8)
    ax[0].set(title="trajectory error (per robot)", xlabel="iteration", ylabel="mean squared error")
    ax[0].legend(fontsize=7)
    ax[1].set(title="body mass (dashed: true)", xlabel="iteration", ylabel="kg")
    ax[2].set(title="leg friction (dashed: true)", xlabel="iteration", ylabel="Coulomb coefficient")
    t = np.arange(q_rec.shape[0]) * dt
    ax[3].plot(t, q_rec[:, 0, 0], "k", lw=2.5, label="recorded")
    ax[3].plot(t, q_first[:, 0, 0], color="tab:red", ls=":", label="initial guess")
    ax[3].plot(t, q_fit[:, 0, 0], color="tab:orange", ls="--", label="fitted")
    ax[3].set(title="robot 0: body x", xlabel="time (s)", ylabel="m")
    ax[3].legend(fontsize=7)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()

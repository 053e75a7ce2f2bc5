"""``traydesign params show``: derived physical properties of a configuration."""

from __future__ import annotations

from .common import add_system_args, load_system, print_json


def register(sub) -> None:
    p = sub.add_parser("params", help="show physical parameters and derived properties")
    ps = p.add_subparsers(dest="params_command", required=True, metavar="ACTION")
    show = ps.add_parser("show", help="masses, combined CoM, effective length, natural frequency")
    add_system_args(show)
    show.add_argument("--json", action="store_true", help="print one JSON object")
    show.set_defaults(func=run_show)


def run_show(args) -> int:
    system = load_system(args)
    d = system.derived()
    if args.json:
        print_json(d)
        return 0
    c = d["combined_com_body_m"]
    print(f"system {d['name']}: tray {d['tray_mass_kg']:.3f} kg + object {d['object_mass_kg']:.3f} kg "
          f"= {d['combined_mass_kg']:.3f} kg")
    print(f"  combined CoM (body frame, pivot origin): [{c[0]:+.4f}, {c[1]:+.4f}, {c[2]:+.4f}] m")
    print(f"  pendulum length l = {d['length_m']:.3f} m; pivot to combined CoM = "
          f"{d['length_to_combined_com_m']:.4f} m")
    print(f"  small-swing natural frequency {d['natural_frequency_rad_s']:.3f} rad/s, period "
          f"{d['period_s']:.3f} s (simple pendulum of length l: {d['simple_pendulum_period_s']:.3f} s)")
    print(f"  mu = {d['mu']}, {d['n_ropes']} ropes, {d['n_contacts']} contacts")
    return 0

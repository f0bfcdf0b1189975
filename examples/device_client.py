#!/usr/bin/env python3
"""A haptic device client for ``hapticnav teleop --input udp:PORT``: an emulated device, and
the place to plug in a real one.

It speaks only the documented wire format (``docs/device-bridge.md``) with the standard
library's ``socket`` and ``struct``; it imports nothing from hapticnav, so it can run on the
device's own computer (Python 3.8+, numpy not needed).

Every tick (``--rate``, default 1 kHz) it reads the handle, sends it to the simulation, reads
the force the simulation answered and renders it. The emulated device is a handle mass-damper
in an 80 mm ball held by a spring-damper hand that follows a script (``--hand script``: take
off, push forward, let go) or your keys (``--hand keyboard``, in a terminal: W/S, A/D, R/F move
the hand by 4 mm, Space toggles the hand on/off, C centres, Q quits). It prints the force it
receives and the measured round trip.

Examples::

    hapticnav teleop --input udp:47000 &                   # the simulation (waits for packets)
    python examples/device_client.py --port 47000           # the scripted flight
    python examples/device_client.py --port 47000 --hand keyboard
    python examples/device_client.py --port 47000 --silent-after 8   # then watch the watchdog

To drive a real device, replace :class:`EmulatedDevice` by a class with the same four methods
(``position``, ``hand_on``, ``render``, ``step``); see :class:`ForceDimensionDevice` for where
the vendor SDK's calls go.
"""

from __future__ import annotations

import argparse
import math
import os
import select
import socket
import struct
import sys
import time

# ---------------------------------------------------------------------------- the wire format
PACKET = struct.Struct("<4sId3dB")  # 41 bytes, little-endian, both directions
DEVICE_MAGIC = b"HNDV"  # device -> sim: seq, device time s, handle position m, buttons
SIM_MAGIC = b"HNSM"  # sim -> device: last seq received, sim time s, force N, flags
BUTTON_HAND_ON = 0x01  # buttons bit 0: the hand holds the handle (dead-man)
FLAG_HAPTIC_ON = 0x01  # flags bit 0: render the force
FLAG_WATCHDOG = 0x02  # flags bit 1: the sim's watchdog tripped (it heard nothing for 0.5 s)
FLAG_RUN_ENDED = 0x04  # flags bit 2: the run is over

WORKSPACE_RADIUS_M = 0.08  # the sim's master workspace: a ball about the centre
MAX_FORCE_N = 12.0  # the sim never sends more; clamp again here, it is your device


def norm(v) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


# ---------------------------------------------------------------------------- devices
class EmulatedDevice:
    """A three-axis handle (mass ``m`` kg, damping ``b`` N s/m) in a ball of radius ``R`` m,
    held by a hand: a spring-damper (``k_hand`` N/m, ``b_hand`` N s/m) towards ``hand_target``
    while ``hand`` is on. Semi-implicit Euler at the loop's tick."""

    def __init__(self, m=0.2, b=2.0, k_hand=200.0, b_hand=8.0, radius=WORKSPACE_RADIUS_M):
        self.m, self.b, self.k_hand, self.b_hand, self.radius = m, b, k_hand, b_hand, radius
        self.p = [0.0, 0.0, 0.0]
        self.v = [0.0, 0.0, 0.0]
        self.force = [0.0, 0.0, 0.0]
        self.hand = False
        self.hand_target = [0.0, 0.0, 0.0]

    def position(self):
        return self.p

    def hand_on(self) -> bool:
        return self.hand

    def render(self, force) -> None:
        self.force = list(force)

    def step(self, dt: float) -> None:
        for i in range(3):
            f = self.force[i] - self.b * self.v[i]
            if self.hand:
                f += self.k_hand * (self.hand_target[i] - self.p[i]) - self.b_hand * self.v[i]
            self.v[i] += dt * f / self.m
            self.p[i] += dt * self.v[i]
        r = norm(self.p)
        if r > self.radius:  # the mechanical stop: back onto the ball, no outward speed
            n = [c / r for c in self.p]
            self.p = [c * self.radius for c in n]
            outward = sum(self.v[i] * n[i] for i in range(3))
            if outward > 0:
                self.v = [self.v[i] - outward * n[i] for i in range(3)]


class ForceDimensionDevice:
    """Where a real device goes (sketch; not run here). With the Force Dimension SDK (omega.x,
    delta.x, sigma.x; C API in ``dhdc.h``):

    - open: ``dhdOpen()``; ``dhdEnableForce(DHD_ON)``;
    - ``position``: ``dhdGetPosition(&px, &py, &pz)`` (m, the device's frame: map its axes
      and centre onto the sim's master frame, x forward, y left, z up, and scale its
      workspace into the ``WORKSPACE_RADIUS_M`` ball);
    - ``hand_on``: ``dhdGetButton(0)`` (or the gripper / a foot pedal as the dead-man);
    - ``render``: ``dhdSetForce(fx, fy, fz)`` (N; mapped back to the device's frame);
    - close: ``dhdSetForce(0, 0, 0)``; ``dhdClose()``.

    With CHAI3D (Falcon, Omega, Phantom ... through one interface): ``cHapticDeviceHandler
    handler; handler.getDevice(device, 0); device->open();`` then
    ``device->getPosition(cVector3d&)``, ``device->getUserSwitch(0, bool&)``,
    ``device->setForce(cVector3d)`` and ``device->close()``. Call them from Python through
    your binding of choice, or port this loop (40 lines) to C++.

    ``step`` does nothing on a real device (physics happens in the hardware).
    """

    def __init__(self):
        raise NotImplementedError("plug your device SDK in here (see the docstring)")


# ---------------------------------------------------------------------------- hands
# The scripted hand: (time s, hand target in m or None = hands off). Take off (handle up),
# push forward, let go.
SCRIPT = [
    (0.0, None),
    (0.5, (0.0, 0.0, 0.03)),
    (4.0, (0.03, 0.0, 0.0)),
    (8.0, None),
]


def scripted_hand(device: EmulatedDevice, t: float) -> None:
    target = None
    for t_start, p in SCRIPT:
        if t >= t_start:
            target = p
    device.hand = target is not None
    if target is not None:
        device.hand_target = list(target)


class KeyboardHand:
    """Keys in a raw terminal move the hand target (4 mm a press)."""

    KEYS = {"w": (0, 1), "s": (0, -1), "a": (1, 1), "d": (1, -1), "r": (2, 1), "f": (2, -1)}

    def __init__(self, step_m=0.004):
        import termios
        import tty

        if not sys.stdin.isatty():
            raise SystemExit("device_client: --hand keyboard needs a terminal on stdin")
        self.step = step_m
        self._fd = sys.stdin.fileno()
        self._saved = termios.tcgetattr(self._fd)
        tty.setcbreak(self._fd)
        self.quit = False

    def __call__(self, device: EmulatedDevice, t: float) -> None:
        while select.select([sys.stdin], [], [], 0.0)[0]:
            key = os.read(self._fd, 1).decode(errors="ignore").lower()
            if key in self.KEYS:
                axis, sign = self.KEYS[key]
                target = device.hand_target
                target[axis] = max(-0.08, min(0.08, target[axis] + sign * self.step))
            elif key == " ":
                device.hand = not device.hand
            elif key == "c":
                device.hand_target = [0.0, 0.0, 0.0]
            elif key == "q":
                self.quit = True

    def restore(self) -> None:
        import termios

        termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)


# ---------------------------------------------------------------------------- the loop
def run(args) -> int:
    sim = (args.host, args.port)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setblocking(False)
    device = EmulatedDevice()
    hand = KeyboardHand() if args.hand == "keyboard" else scripted_hand
    log = open(args.log, "w") if args.log else None
    if log:
        log.write("wall_s,sequence,sim_time_s,fx,fy,fz,flags,rtt_s\n")
    sent_at = {}  # sequence -> send time, for the round trip
    rtts = []
    force = (0.0, 0.0, 0.0)
    flags = 0
    seq = 0
    dt = 1.0 / args.rate
    t0 = time.monotonic()
    next_tick = t0
    next_print = t0
    try:
        while True:
            now = time.monotonic()
            t = now - t0
            if args.duration is not None and t >= args.duration:
                break
            if getattr(hand, "quit", False):
                break
            # 1. The replies were read while waiting for this tick (step 5).
            if flags & FLAG_RUN_ENDED:
                print("device_client: the simulation ended the run", flush=True)
                break
            # 2. Render it (only while the sim says haptic on; clamp, it is your device).
            f = force if flags & FLAG_HAPTIC_ON else (0.0, 0.0, 0.0)
            magnitude = norm(f)
            if not math.isfinite(magnitude):
                f = (0.0, 0.0, 0.0)
            elif magnitude > MAX_FORCE_N:
                f = tuple(c * MAX_FORCE_N / magnitude for c in f)
            device.render(f)
            # 3. The hand, then the device (a real device: nothing to integrate).
            hand(device, t)
            device.step(dt)
            # 4. Send the handle (unless told to fall silent, to watch the watchdog).
            if args.silent_after is None or t < args.silent_after:
                seq = (seq + 1) % (1 << 32)
                p = device.position()
                buttons = BUTTON_HAND_ON if device.hand_on() else 0
                sock.sendto(PACKET.pack(DEVICE_MAGIC, seq, t, p[0], p[1], p[2], buttons), sim)
                sent_at[seq] = now
                if len(sent_at) > 4096:
                    sent_at.pop(next(iter(sent_at)))
            if now >= next_print:
                next_print += 1.0 / args.print_rate
                rtt_ms = 1e3 * sorted(rtts)[len(rtts) // 2] if rtts else float("nan")
                state = "WATCHDOG" if flags & FLAG_WATCHDOG else (
                    "haptic on" if flags & FLAG_HAPTIC_ON else "haptic off")  # fmt: skip
                p = device.position()
                print(
                    f"t {t:6.2f} s  p_m [{p[0]:+.3f} {p[1]:+.3f} {p[2]:+.3f}] m  "
                    f"f_f [{force[0]:+6.2f} {force[1]:+6.2f} {force[2]:+6.2f}] N  {state}  "
                    f"rtt {rtt_ms:.2f} ms",
                    flush=True,
                )
            # 5. Wait for the next tick, reading every reply as it arrives (its arrival time
            #    gives the round trip to the microsecond, not to the tick).
            next_tick += dt
            while True:
                delay = next_tick - time.monotonic()
                if delay <= 0 or not select.select([sock], [], [], delay)[0]:
                    break
                try:
                    data, _ = sock.recvfrom(64)
                except OSError:  # nobody listening yet (ICMP port unreachable): keep going
                    continue
                arrived = time.monotonic()
                if len(data) != PACKET.size:
                    continue
                magic, ack, sim_t, fx, fy, fz, flags = PACKET.unpack(data)
                if magic != SIM_MAGIC:
                    continue
                if ack in sent_at:
                    rtts.append(arrived - sent_at.pop(ack))
                    del rtts[:-1000]
                force = (fx, fy, fz)  # the newest reply wins
                if log:
                    rtt = rtts[-1] if rtts else float("nan")
                    log.write(f"{arrived:.6f},{ack},{sim_t:.6f},{fx},{fy},{fz},{flags},{rtt}\n")
            if next_tick < time.monotonic() - dt:
                next_tick = time.monotonic()  # fell behind: do not try to catch up
    except KeyboardInterrupt:
        pass
    finally:
        if isinstance(hand, KeyboardHand):
            hand.restore()
        if log:
            log.close()
        sock.close()
    if rtts:
        ordered = sorted(rtts)
        print(
            f"device_client: {seq} packets sent; round trip median "
            f"{1e3 * ordered[len(ordered) // 2]:.3f} ms, max {1e3 * ordered[-1]:.3f} ms"
        )
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--host", default="127.0.0.1", help="the simulation's address")
    parser.add_argument("--port", type=int, required=True, help="the simulation's UDP port")
    parser.add_argument("--rate", type=float, default=1000.0, help="loop rate, Hz")
    parser.add_argument("--hand", choices=["script", "keyboard"], default="script")
    parser.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    parser.add_argument(
        "--silent-after", type=float, default=None, help="stop sending after S seconds"
    )
    parser.add_argument("--print-rate", type=float, default=5.0, help="console lines per s")
    parser.add_argument("--log", default=None, help="CSV of every reply received")
    args = parser.parse_args(argv)
    for name in ("rate", "print_rate"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value > 0):
            parser.error(f"--{name.replace('_', '-')}: got {value!r}; allowed: a number > 0")
    if not 0 < args.port < 65536:
        parser.error(f"--port: got {args.port!r}; allowed: 1..65535")
    return run(args)


if __name__ == "__main__":
    sys.exit(main())

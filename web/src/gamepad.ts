// The gamepad in the W3C "standard" mapping (https://w3c.github.io/gamepad/#remapping): axes 0/1
// the left stick, 2/3 the right stick (up is negative); buttons 4/5 the bumpers (LB, RB), 6/7 the
// analog triggers (LT, RT). A radial dead zone on each stick, rescaled so that motion starts from
// 0 at its edge (no jump to 15 % speed), and a deadman: nothing jogs unless LB is held.
//
// Mapping (the one of ROS teleop_twist_joy and MoveIt Servo's gamepad example, base frame):
// left stick up/down = tool ±x, left/right = tool ±y, right stick up/down = ±z, right stick
// left/right = yaw rate about z; RT opens the gripper and LT closes it, at a rate. In direct mode
// the left stick's up/down jogs the selected joint.

/** One stick through a radial dead zone: |v| < dz → 0; beyond, the magnitude (|v| - dz) / (1 - dz),
 *  clamped to 1, in the stick's own direction. */
export function radialDeadZone(x: number, y: number, dz: number): [number, number] {
  const m = Math.hypot(x, y);
  if (!(m > dz) || dz >= 1) return [0, 0];
  const scaled = Math.min(1, (m - dz) / (1 - dz));
  return [(x / m) * scaled, (y / m) * scaled];
}

export interface PadReading {
  id: string;
  /** The deadman button is held. */
  deadman: boolean;
  /** Tool axes -1..1 after the dead zones [x, y, z, roll, pitch, yaw], whether or not the deadman is held. */
  axes: number[];
  /** The left stick's up/down after its dead zone (direct mode: the selected joint), up positive. */
  joint: number;
  /** Gripper rate -1 (close) .. 1 (open): RT - LT, their own small dead zone. */
  gripper: number;
}

export interface PadConfig { deadZone: number; deadmanButton: number }
export const PAD_DEFAULTS: PadConfig = { deadZone: 0.15, deadmanButton: 4 };

const button = (p: Gamepad, i: number): { pressed: boolean; value: number } => {
  const b = p.buttons[i] as GamepadButton | number | undefined;
  if (b === undefined || b === null) return { pressed: false, value: 0 };
  if (typeof b === 'number') return { pressed: b > 0.5, value: b };  // old Chrome gave numbers
  return { pressed: b.pressed, value: b.value };
};

/** The first connected pad's reading, or null without one. */
export function readGamepad(cfg: PadConfig = PAD_DEFAULTS): PadReading | null {
  const pads = navigator.getGamepads ? navigator.getGamepads() : [];
  for (const p of pads) {
    if (!p || !p.connected) continue;
    const ax = (i: number) => { const v = p.axes[i]; return typeof v === 'number' && Number.isFinite(v) ? v : 0; };
    const [lx, ly] = radialDeadZone(ax(0), ax(1), cfg.deadZone);
    const [rx, ry] = radialDeadZone(ax(2), ax(3), cfg.deadZone);
    const trig = (i: number) => { const v = button(p, i).value; return v > 0.05 ? v : 0; };
    // Stick up is negative: up = +x (away from the operator), left = +y, right stick up = +z, left = +yaw.
    return { id: p.id, deadman: button(p, cfg.deadmanButton).pressed, axes: [-ly, -lx, -ry, 0, 0, -rx], joint: -ly, gripper: trig(7) - trig(6) };
  }
  return null;
}

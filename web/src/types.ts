import type { ClientMessage } from './api_types';
import type { InputState, InputWelcome } from './input_types';

// Message shapes of the station API v1 (docs/api.md). Only the fields the UI reads are typed;
// everything is optional-tolerant because a station may omit parts (e.g. legacy devices).

/** A bus servo's health in the state (device.servos; empty for PWM backends). */
export interface ServoHealth { channel: number; id: number; faults: string[]; stale: boolean; silent_s: number;
  replies: number; missed: number; load_percent: number; voltage_v: number; temperature_c: number }
export interface JointInfo { name: string; min_deg: number; max_deg: number; home_deg: number; frame?: number; servo_channel?: number;
  /** The frame the joint turns about the z of, in state frame `frame` (3x4 row-major, mm); absent: that frame itself. */
  T_frame_axis?: number[] }
export interface LinkInfo { from: number; to: number; radius_mm: number }
/** One URDF <visual> (docs/api.md, welcome): a shape at frames[frame] * T_frame_shape (mm). */
export interface VisualInfo {
  frame: number; link: string; T_frame_shape: number[]; kind: 'box' | 'cylinder' | 'sphere' | 'mesh'; material?: string;
  size_mm?: number[]; radius_mm?: number; length_mm?: number; mesh_url?: string | null; mesh_path?: string; scale?: number[];
  /** On the gripper's jaw: placed at the state's gripper_joint frame (the jaw link) * T_frame_shape instead. */
  jaw?: boolean;
}
/** The model's jaw joint (docs/api.md, welcome): what the gripper command drives, closed .. open. */
export interface GripperJointInfo { name: string; link: string; type: 'revolute' | 'prismatic'; frame: number;
  closed_deg?: number; open_deg?: number; closed_mm?: number; open_mm?: number }
export interface ModelInfo { name: string; dof: number; joints: JointInfo[]; gripper: boolean; gripper_joint?: GripperJointInfo | null; gripper_channel?: number;
  links: LinkInfo[]; visuals?: VisualInfo[] }

export type SceneItem =
  | { id?: string; kind: 'keep_out_sphere'; center_mm: number[]; radius_mm: number }
  | { id?: string; kind: 'keep_out_box' | 'keep_in_box'; min_mm: number[]; max_mm: number[] }
  /** A keep-out cylinder: its length centred on center_mm along the unit axis. */
  | { id?: string; kind: 'keep_out_cylinder'; center_mm: number[]; axis: number[]; radius_mm: number; length_mm: number }
  /** A keep-out triangle mesh in the base frame (mm). */
  | { id?: string; kind: 'keep_out_mesh'; vertices_mm: number[][]; triangles: number[][] }
  | { id?: string; kind: 'plane'; point_mm: number[]; normal: number[] }
  | { id?: string; kind: 'line'; point_mm: number[]; direction: number[] }
  | { id?: string; kind: 'object'; shape: 'box' | 'sphere' | 'cylinder'; size_mm?: number[]; radius_mm?: number;
      height_mm?: number; position_mm: number[]; zyx_deg: number[] };

export interface SceneDoc { version: number; items: SceneItem[] }

/** welcome.planning (docs/api.md): the planner's algorithms and the clearance thresholds (mm). */
export interface PlanningInfo { algorithms: string[]; slow_within_mm: number; stop_at_mm: number;
  /** What the arm collides with: capsules around the links (DH models) or the URDF's collision shapes. */
  collision_geometry?: 'capsules' | 'urdf' }

export interface Welcome {
  type: 'welcome'; api: number; client: number; model: ModelInfo; scene: SceneDoc;
  robot: string; firmware: string; telemetry_hz: number;
  /** The operating modes the station knows (the mode buttons list them). */
  modes?: string[];
  /** Null with `telearm run --no-collision` (no planning, no clearance). */
  planning?: PlanningInfo | null;
  camera?: CameraInfo | null;
  /** The input sources this station has (docs/input.md); absent on a station without them. */
  input?: InputWelcome;
}

/** The closest pair of the commanded arm and the scene (or itself), base frame, mm. */
export interface Clearance { distance_mm: number; contact: boolean; between: string; point_a_mm: number[]; point_b_mm: number[] }
/** The tool's linear-velocity manipulability ellipsoid for unit joint speed: radii mm/s per rad/s, unit axes (base frame). */
export interface Ellipsoid { radii_mm_s: number[]; axes: number[][] }

/** A planned, timed path (the reply to `plan`, and to tool_pose / joint_target in mode planned). */
export interface Plan {
  id: number; algorithm: string; waypoints_deg: number[][]; duration_s: number; planning_time_s: number;
  samples_t_s: number[]; samples_deg: number[][]; tool_path_mm: number[][];
  solve_time_s?: number; checks?: number; goals_valid?: number; padding_mm?: number;
}
/** One IK solution of a pose (ik_branches): free, or why not (e.g. which pair collides). */
export interface IkBranch { joints_deg: number[]; free: boolean; why?: string }
/** A 2-joint slice of the configuration space (cspace_slice): n*n '0'/'1', row r = joint j's cell r, column c = joint i's cell c. */
export interface CspaceSlice { joints: number[]; names?: string[]; cells: number; lo_deg: number[]; hi_deg: number[]; fixed_deg: number[]; blocked: string;
  blocked_count?: number }

export interface ToolPose { position_mm: number[]; zyx_deg: number[] }

export interface StateMsg {
  type: 'state'; seq: number; t_s: number; state: string; mode: string; step?: string;
  q_commanded_deg: number[]; q_measured_deg: number[]; gripper_open?: number;
  tool?: ToolPose & { approach_deg?: number[]; frame3?: ToolPose; n?: number[]; s?: number[]; a?: number[]; node_N?: number[]; node_L?: number[] };
  tool_measured?: ToolPose; measured_valid?: boolean;
  frames_commanded?: number[][]; frames_measured?: number[][];
  /** The jaw joint's value and the jaw link's frame (row-major 3x4, mm) on each arm. */
  gripper_joint?: { name: string; commanded_deg?: number; measured_deg?: number; commanded_mm?: number; measured_mm?: number;
                    frame_commanded: number[]; frame_measured: number[] };
  reachability?: string; residual_mm?: number; residual_deg?: number;
  speed_scale?: number; manipulability?: number;
  device?: { status?: string; pulses_us?: number[]; commanded_us?: number[]; outputs_on?: boolean; telemetry_age_s?: number;
             servos?: ServoHealth[] };
  link?: { rtt_p50_ms?: number; rtt_p99_ms?: number; frames_sent?: number; frames_received?: number; retransmits?: number;
           crc_errors?: number; timeouts?: number; device_crc_errors?: number };
  lease?: { holder: number | null; you: boolean };
  recording?: { active: boolean; session: number | string | null };
  /** The player (waypoints, replay, an executed plan): idle / playing / paused, time along it. */
  trajectory?: { state: string; index: number; count: number; speed: number; t_s?: number; duration_s?: number; reason?: string };
  clearance?: Clearance | null;
  ellipsoid?: Ellipsoid | null;
  grasped?: string | null;
  control?: { rate_hz?: number; overruns?: number; cycle_p99_us?: number };
  /** Which input source drives, its clutch and scale (docs/input.md). */
  input?: InputState;
}

/** The station's link report (docs/api.md), pushed after each answered WebSocket ping (every 500 ms). */
export interface LinkReport { type: 'link'; rtt_ms: number | null; rtt_min_ms: number | null; jitter_ms: number;
  stale_after_ms: number; speed_scale: number; last_age_ms: number | null; dropped_old: number; dropped_out_of_order: number }

/** welcome.camera (docs/api.md): the camera relay's WebSocket path and what it sends; null without --camera. */
export interface CameraInfo { url: string; max_fps: number; width: number; height: number; source?: string }

export interface Reply { type: 'reply'; id?: number | string; ok: boolean; code?: string; error?: string; [k: string]: unknown }

/** What the page sends: exactly the station's messages, generated from its registry
 *  (api_types.ts, `telearm api-schema --typescript`), so a field the station does not know is a
 *  compile error here rather than a `bad_message` at run time. */
export type Msg = ClientMessage;

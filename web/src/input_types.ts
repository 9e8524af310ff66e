// The operator input sources' state and welcome fields (docs/api.md, docs/input.md): which source
// drives (browser, leader arm, IMU, phone), its clutch and motion scale. The messages themselves
// (input_select, clutch, input_scale, input_sample) come from the station's registry (api_types.ts).
import type { InputSelectMsg } from './api_types';

export type InputSourceName = InputSelectMsg['source'];

/** state.input: the selected source, its clutch, scale and why it last let go. */
export interface InputState {
  source: InputSourceName; engaged: boolean; status: 'following' | 'ramping' | 'disengaged' | 'stale' | string;
  scale: number; reason?: string;
  /** The mapping (leader: absolute|relative; imu, phone: orientation|tilt) and, leader only, how
   *  far leader and follower disagree (the worst joint). */
  mapping?: 'absolute' | 'relative' | 'orientation' | 'tilt'; error_deg?: number; error_joint?: number;
  sources: { name: InputSourceName; available: boolean; age_ms?: number; samples?: number; errors?: number; last_error?: string }[];
}
/** welcome.input: the sources this station has (the device's own line for each), the scale's range. */
export interface InputWelcome { sources: InputSourceName[]; devices?: Record<string, string>; scale_min: number; scale_max: number; engage_threshold_deg?: number }

// The operator input sources' messages, state and welcome fields (docs/api.md "Input sources"):
// which source drives (browser, leader arm, IMU, phone), its clutch and motion scale, and the
// phone's orientation samples. The Input panel, the phone tilt and the touch jog use them.
import type { App } from './app';
import type { Msg, Reply } from './types';

export type InputSourceName = 'browser' | 'leader' | 'imu' | 'phone';

export interface InputSelectMsg { type: 'input_select'; id?: number | string; source: InputSourceName }
export interface ClutchMsg { type: 'clutch'; id?: number | string; engaged: boolean }
export interface InputScaleMsg { type: 'input_scale'; id?: number | string; source: InputSourceName; scale: number }
/** The phone's orientation: a unit quaternion [w, x, y, z] of the device in the page's reference
 *  frame; for the phone the deadman is the clutch (false→true engages, true→false disengages). */
export interface InputSampleMsg { type: 'input_sample'; id?: number | string; source: 'phone'; orientation_wxyz: number[]; deadman: boolean }
export type InputMsg = InputSelectMsg | ClutchMsg | InputScaleMsg | InputSampleMsg;

/** state.input: the selected source, its clutch, scale and why it last let go. */
export interface InputState {
  source: InputSourceName; engaged: boolean; status: 'following' | 'ramping' | 'disengaged' | 'stale' | string;
  scale: number; reason?: string; error_deg?: number;
  sources: { name: InputSourceName; available: boolean; age_ms?: number }[];
}
/** welcome.input: the sources this station has and the scale's range. */
export interface InputWelcome { sources: InputSourceName[]; scale_min: number; scale_max: number }

/** Sends one input message. The station's registry (api_types.ts, generated) is the page's
 *  message type; these go through it as the contract above says until it is regenerated. */
export function sendInput(app: App, m: InputMsg): Promise<Reply> {
  return app.send(m as unknown as Msg);
}

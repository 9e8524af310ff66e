// "Planning": a goal (the Tool pose panel's target, or joint angles: typed, copied from the
// sliders or picked from the IK branches), the algorithm and time budget, Plan / Execute / Clear,
// and Branches (every IK solution of the pose target, drawn as ghosts; picking one makes it the
// joint goal). Plan never moves the arm: its tool path is drawn and the ghost runs along it until
// Execute (the operator's click) or Clear. The clearance read-out sits in "Mode & arming".
import type { PlanMsg } from './api_types';
import type { App } from './app';
import type { CspacePanel } from './cspace_panel';
import { clearanceBand, type PlanView } from './plan_view';
import { $, fmt, vec } from './ui';
import type { IkBranch, Plan, StateMsg, Welcome } from './types';

const poseIds = ['pose-x', 'pose-y', 'pose-z', 'pose-yaw', 'pose-pitch', 'pose-roll'];

export class PlanningPanel {
  plan: Plan | null = null;
  branches: IkBranch[] = [];
  private executed = false;
  private stopNoted = '';  // the station's stop reason already noted
  private picked = -1;
  private goalInputs: HTMLInputElement[] = [];
  private goalFilled = false;
  private dof = 0;
  private clearanceKey = '';

  constructor(private readonly app: App, private readonly planView: PlanView, private readonly cspace: CspacePanel) {
    $('plan-plan').onclick = () => void this.doPlan();
    $('plan-execute').onclick = () => void this.execute();
    $('plan-clear').onclick = () => this.clear();
    $('plan-branches').onclick = () => void this.askBranches();
    $('plan-goal-sliders').onclick = () => {
      this.goalInputs.forEach((el, i) => { el.value = Number($<HTMLInputElement>(`joint-slider-${i}`).value).toFixed(1); });
      $<HTMLSelectElement>('plan-goal').value = 'joints';
    };
  }

  onWelcome(w: Welcome): void {
    this.dof = w.model.joints.length;
    // The welcome's names: the registry checks them against its own list (bad_message otherwise).
    const sel = $<HTMLSelectElement>('plan-algorithm');
    const algos = w.planning?.algorithms?.length ? w.planning.algorithms : ['rrt_connect'];
    const was = sel.value;
    sel.innerHTML = '';
    for (const a of algos) { const o = document.createElement('option'); o.value = a; o.textContent = a.replace(/_/g, '-'); sel.appendChild(o); }
    if (algos.includes(was)) sel.value = was;
    const box = $('plan-joints');
    const old = this.goalInputs.map((el) => el.value);
    box.innerHTML = '';
    this.goalInputs = w.model.joints.map((j, i) => {
      const label = document.createElement('label');
      label.title = `Goal angle of ${j.name} (${j.min_deg}° … ${j.max_deg}°)`;
      label.textContent = j.name;
      const el = document.createElement('input');
      el.type = 'number'; el.step = '1'; el.min = String(j.min_deg); el.max = String(j.max_deg);
      el.id = `plan-joint-${i}`; el.dataset.testid = `plan-joint-${i}`;
      el.value = old[i] ?? '';
      label.appendChild(el);
      box.appendChild(label);
      return el;
    });
    this.goalFilled = this.goalInputs.every((el) => el.value !== '');
    // `telearm run --no-collision`: no collision model, so nothing to plan, branch-check or slice.
    const off = w.planning === null;
    for (const id of ['plan-plan', 'plan-branches', 'cs-slice']) $(id).toggleAttribute('disabled', off);
    if (off) this.status('planning is off: the station runs without collision checking (--no-collision)');
    else if (!this.plan) this.status('no plan');
  }

  /** The goal as the selected source gives it, or a message saying what is missing. */
  private goal(): { joints_deg: number[] } | { position_mm: number[]; zyx_deg: number[] } | string {
    if ($<HTMLSelectElement>('plan-goal').value === 'joints') {
      const q = this.goalInputs.map((el) => (el.value.trim() === '' ? NaN : Number(el.value)));
      if (q.length !== this.dof || q.some((x) => !Number.isFinite(x))) return `plan: the joint goal needs ${this.dof} angles (deg); got ${this.goalInputs.map((el) => el.value || '(empty)').join(', ')}`;
      return { joints_deg: q };
    }
    return this.poseTarget();
  }

  private poseTarget(): { position_mm: number[]; zyx_deg: number[] } | string {
    const v = poseIds.map((id) => ($<HTMLInputElement>(id).value.trim() === '' ? NaN : Number($<HTMLInputElement>(id).value)));
    if (v.some((x) => !Number.isFinite(x))) return 'the pose target needs all six fields of the Tool pose panel (x, y, z mm; yaw, pitch, roll deg): press "From current" there';
    return { position_mm: v.slice(0, 3), zyx_deg: v.slice(3) };
  }

  private status(text: string, failed = false): void {
    const el = $('plan-status');
    el.textContent = text;
    el.classList.toggle('failed', failed);
  }

  private async doPlan(): Promise<void> {
    const goal = this.goal();
    if (typeof goal === 'string') { this.app.note(goal, 'error'); this.status(goal, true); return; }
    const budget = Number($<HTMLInputElement>('plan-budget').value);
    const seedText = $<HTMLInputElement>('plan-seed').value.trim();
    const seed = seedText === '' ? undefined : Number(seedText);
    if (!(budget >= 0.01 && budget <= 10)) { this.status(`plan: the time budget must be 0.01..10 s, got "${$<HTMLInputElement>('plan-budget').value}"`, true); return; }
    if (seed !== undefined && !(Number.isInteger(seed) && seed >= 0 && seed <= 2147483647)) { this.status(`plan: the seed must be an integer 0..2147483647, got "${seedText}"`, true); return; }
    this.status('planning…');
    const r = await this.app.send({ type: 'plan', ...goal, algorithm: $<HTMLSelectElement>('plan-algorithm').value as PlanMsg['algorithm'], time_budget_s: budget,
      ...(seed !== undefined ? { seed } : {}) });
    if (!r.ok) {
      this.setPlan(null);
      this.status(`no plan — ${r.code ?? 'error'}: ${r.error ?? ''}`, true);
      return;
    }
    this.setPlan(r.plan as Plan, false);
  }

  /** A plan from a reply (plan, or tool_pose / joint_target in mode planned, which run it at once: `running`). */
  setPlan(plan: Plan | null, running = false): void {
    this.plan = plan;
    this.executed = running;
    this.planView.showPlan(plan);
    if (running) this.planView.stopPreview();
    this.cspace.setPlan(plan);
    const el = $('plan-status');
    el.dataset.planId = plan ? String(plan.id) : '';
    el.dataset.planPoints = String(this.planView.info().toolPathPoints);
    el.dataset.waypoints = plan ? String(plan.waypoints_deg.length) : '0';
    if (plan) this.status(`plan ${plan.id} (${plan.algorithm}): ${plan.waypoints_deg.length} waypoints, ${fmt(plan.duration_s, 2)} s long, ` +
      `planned in ${fmt(plan.planning_time_s * 1000, 1)} ms${plan.checks !== undefined ? ` (${plan.checks} collision checks)` : ''}${running ? ' — running' : ' — Execute runs it'}`);
    else this.status('no plan');
    this.updateButtons(this.app.conn.lastState);
  }

  private async execute(): Promise<void> {
    if (!this.plan) return;
    const r = await this.app.send({ type: 'execute' });
    if (!r.ok) { this.status(`execute refused — ${r.code ?? 'error'}: ${r.error ?? ''}`, true); return; }
    this.executed = true;
    this.planView.stopPreview();
    this.status(`executing plan ${r.plan_id ?? this.plan.id} (${fmt(Number(r.duration_s ?? this.plan.duration_s), 2)} s)`);
    this.updateButtons(this.app.conn.lastState);
  }

  clear(): void {
    this.setPlan(null);
    this.branches = [];
    this.picked = -1;
    this.planView.setBranches(null);
    this.renderBranches('');
  }

  private async askBranches(): Promise<void> {
    const p = this.poseTarget();
    if (typeof p === 'string') { this.app.note(`branches: ${p}`, 'error'); return; }
    const r = await this.app.send({ type: 'ik_branches', ...p });
    if (!r.ok) { this.branches = []; this.planView.setBranches(null); this.renderBranches(`no branches — ${r.code ?? 'error'}: ${r.error ?? ''}`); return; }
    this.branches = (r.branches as IkBranch[] | undefined) ?? [];
    this.picked = -1;
    this.planView.setBranches(this.branches);
    const free = this.branches.filter((b) => b.free).length;
    this.renderBranches(`${this.branches.length} IK solutions (${r.method ?? '?'}), ${free} free, for p (${vec(p.position_mm, 0)}) mm`);
  }

  private pick(k: number): void {
    const b = this.branches[k];
    if (!b) return;
    this.picked = k;
    this.goalInputs.forEach((el, i) => { el.value = b.joints_deg[i].toFixed(2); });
    $<HTMLSelectElement>('plan-goal').value = 'joints';
    this.planView.setBranches(this.branches, k);
    this.renderBranches(null);
    this.app.note(`plan goal: IK branch ${k + 1}${b.free ? '' : ' (it collides: planning to it fails)'} — press Plan, then Execute`);
  }

  private renderBranches(head: string | null): void {
    const ol = $('branch-list');
    if (head !== null) ol.dataset.head = head;
    ol.innerHTML = '';
    ol.dataset.count = String(this.branches.length);
    ol.dataset.free = String(this.branches.filter((b) => b.free).length);
    ol.title = ol.dataset.head ?? '';
    if (!this.branches.length && ol.dataset.head) { const li = document.createElement('div'); li.className = 'small'; li.textContent = ol.dataset.head; ol.appendChild(li); }
    this.branches.forEach((b, k) => {
      const li = document.createElement('li');
      li.dataset.testid = `branch-${k}`;
      li.className = (b.free ? 'free' : 'blocked') + (k === this.picked ? ' picked' : '');
      li.textContent = `q (${vec(b.joints_deg, 0)})° ${b.free ? 'free' : '— ' + (b.why ?? 'collides')}`;
      const use = document.createElement('button');
      use.textContent = k === this.picked ? 'goal' : 'use';
      use.title = 'Make this solution the joint goal (nothing moves until Plan and Execute)';
      use.dataset.testid = `branch-use-${k}`;
      use.onclick = () => this.pick(k);
      li.appendChild(use);
      ol.appendChild(li);
    });
  }

  private updateButtons(st: StateMsg | null): void {
    const armed = !!st && (st.state === 'ARMED' || st.state === 'HOLD');
    $('plan-execute').toggleAttribute('disabled', !(this.plan && !this.executed && armed));
  }

  /** The read-outs (10 Hz): the Execute button, the player while a plan runs, the clearance line. */
  render(st: StateMsg): void {
    if (!this.goalFilled && st.q_commanded_deg?.length === this.goalInputs.length && this.goalInputs.length) {
      this.goalFilled = true;
      this.goalInputs.forEach((el, i) => { if (el.value === '') el.value = st.q_commanded_deg[i].toFixed(1); });
    }
    this.updateButtons(st);
    if (this.executed && this.plan && st.trajectory) {
      const tr = st.trajectory;
      const stopped = tr.state === 'idle' && !!tr.reason;
      const t = stopped ? `stopped at ${fmt(tr.t_s, 2)} s: ${tr.reason}` : tr.state === 'idle' ? 'done' : `${tr.state} ${fmt(tr.t_s, 2)} / ${fmt(tr.duration_s, 2)} s`;
      if (stopped && this.stopNoted !== tr.reason) { this.stopNoted = tr.reason ?? ''; this.app.note(`plan ${this.plan.id}: ${tr.reason}`, 'error'); }
      this.status(`plan ${this.plan.id} (${this.plan.algorithm}): ${this.plan.waypoints_deg.length} waypoints, ${fmt(this.plan.duration_s, 2)} s — ${t}`, stopped);
    }
    const el = $('clearance');
    const c = st.clearance;
    if (!c) {
      if (el.dataset.distanceMm !== '') { el.textContent = 'clearance –'; el.className = 'row small'; el.dataset.distanceMm = ''; el.dataset.band = ''; }
      this.clearanceKey = '';
      return;
    }
    const band = c.contact ? 'stop' : clearanceBand(c.distance_mm, this.planView.planning);
    const text = `${fmt(c.distance_mm, 1)} mm`;
    const key = `${text}|${c.contact}|${c.between}|${band}`;
    if (key === this.clearanceKey) return;
    this.clearanceKey = key;
    el.innerHTML = `clearance <b data-testid="clearance-mm">${text}</b>${c.contact ? ' CONTACT' : ''} · <span data-testid="clearance-between"></span>`;
    (el.querySelector('[data-testid="clearance-between"]') as HTMLElement).textContent = c.between;
    el.className = `row small band-${band}`;
    el.dataset.distanceMm = c.distance_mm.toFixed(1);
    el.dataset.band = band;
  }
}

// "Keep-out & fixtures": add a keep-out sphere or box or a plane beside the tool, the list of
// every scene item (drag it with the 3D gizmo, edit its position and radius, delete it), and the
// scene file (Save downloads the station's document, Load replaces it; `telearm run --scene FILE`
// loads the same files). The scene is the station's: the page shows its pushes.
import type { App } from './app';
import { itemPosition } from './view3d';
import { $, fmt, Throttle, vec } from './ui';
import type { SceneDoc, SceneItem } from './types';

const itemPrefix = { keep_out_sphere: 'sphere', keep_out_box: 'box', keep_in_box: 'keepin', keep_out_cylinder: 'cyl', keep_out_mesh: 'mesh',
  plane: 'plane', line: 'line', object: 'obj' };

function itemLabel(it: SceneItem): string {
  switch (it.kind) {
    case 'keep_out_sphere': return `keep-out sphere r ${fmt(it.radius_mm, 0)}`;
    case 'keep_out_box': return 'keep-out box';
    case 'keep_out_cylinder': return `keep-out cylinder r ${fmt(it.radius_mm, 0)} × ${fmt(it.length_mm, 0)}`;
    case 'keep_out_mesh': return `keep-out mesh (${it.triangles?.length ?? 0} triangles)`;
    case 'keep_in_box': return 'keep-in box';
    case 'plane': return `plane n (${vec(it.normal, 2)})`;
    case 'line': return 'line';
    case 'object': return `object ${it.shape}`;
  }
}

function numberInput(testid: string, value: number, title: string, onChange: (v: number) => void): HTMLInputElement {
  const el = document.createElement('input');
  el.type = 'number'; el.step = '1'; el.value = value.toFixed(1); el.title = title;
  el.dataset.testid = testid;
  el.addEventListener('change', () => { const v = Number(el.value); if (Number.isFinite(v)) onChange(v); });
  return el;
}

export class ScenePanel {
  /** The document as the station last pushed it. */
  scene: SceneDoc = { version: 1, items: [] };
  private selected: string | null = null;
  private pendingSelect: string | null = null;
  // The item gets its id here (in the item), so the page can select it before the scene push.
  private itemSeq = 0;
  private readonly localEdits = new Map<string, SceneItem>(); // sent, not yet confirmed by a scene push
  // Updates per item still waiting for their reply: a push that arrives meanwhile may predate the
  // later ones (two fields edited in a row), so it does not replace the local edit until they are in.
  private readonly inFlight = new Map<string, number>();
  private readonly dragThrottle: Throttle;

  constructor(private readonly app: App) {
    const { view, conn } = app;
    this.dragThrottle = new Throttle(50, (m) => void app.send(m));
    $('add-sphere').onclick = () => { const p = this.toolPos(); void this.addItem({ kind: 'keep_out_sphere', center_mm: [p[0], p[1] + 120, p[2]], radius_mm: 40 }); };
    $('add-box').onclick = () => { const p = this.toolPos(); void this.addItem({ kind: 'keep_out_box', min_mm: [p[0] - 30, p[1] - 150, p[2] - 30], max_mm: [p[0] + 30, p[1] - 90, p[2] + 30] }); };
    $('add-plane').onclick = () => { const p = this.toolPos(); void this.addItem({ kind: 'plane', point_mm: p, normal: [0, 0, 1] }); };

    view.onItemDrag = (id, item) => {
      const { id: _omit, ...body } = item as SceneItem & { id?: string };
      void _omit;
      this.dragThrottle.push({ type: 'scene_update', item_id: id, item: body });
      this.updateItemFields(id, item);
    };
    view.onPick = (id) => { if (id) this.select(id); };
    conn.onScene = (doc) => this.onScene(doc);

    $('scene-save').onclick = () => {
      const blob = new Blob([JSON.stringify(this.scene, null, 1) + '\n'], { type: 'application/json' });
      const a = document.createElement('a');
      a.href = URL.createObjectURL(blob);
      a.download = `telearm-scene-${new Date().toISOString().slice(0, 19).replace(/[:T]/g, '-')}.json`;
      a.click();
      setTimeout(() => URL.revokeObjectURL(a.href), 1000);
    };
    $<HTMLInputElement>('scene-load').onchange = async (ev) => {
      const input = ev.target as HTMLInputElement;
      const file = input.files?.[0];
      input.value = '';
      if (!file) return;
      let doc: unknown;
      try { doc = JSON.parse(await file.text()); } catch (e) { app.note(`${file.name}: not JSON (${(e as Error).message}); the scene is unchanged`, 'error'); return; }
      // The station validates every item and names the bad one; a refused file changes nothing.
      const r = await app.send({ type: 'scene_set', scene: doc as Record<string, unknown> });
      if (r.ok) app.note(`scene loaded from ${file.name}`);
    };
  }

  /** The commanded tool point (mm), where new items go. */
  toolPos(): number[] { return this.app.conn.lastState?.tool?.position_mm?.slice() ?? [200, 0, 150]; }

  /** Adds an item with an id of the page's, and selects it once the station has it. */
  async addItem(item: SceneItem): Promise<void> {
    const id = `${itemPrefix[item.kind]}-${Date.now().toString(36).slice(-4)}${(++this.itemSeq).toString(36)}`;
    this.pendingSelect = id;
    const r = await this.app.send({ type: 'scene_add', item: { ...item, id } });
    if (r.ok) this.selected = id; else if (this.pendingSelect === id) this.pendingSelect = null;
  }

  /** The gizmo leaves the selected item (it goes to the tool, or off). */
  deselect(): void { this.selected = null; this.render(); }

  private select(id: string): void {
    this.selected = id;
    this.app.view.attachItem(id);
    this.render();
  }

  private onScene(doc: SceneDoc): void {
    this.scene = { version: doc.version ?? 1, items: doc.items ?? [] };
    for (const id of [...this.localEdits.keys()]) if (!this.inFlight.get(id)) this.localEdits.delete(id);
    this.app.view.setScene(this.scene);
    if (this.pendingSelect && this.scene.items.some((i) => i.id === this.pendingSelect)) { const id = this.pendingSelect; this.pendingSelect = null; this.select(id); return; }
    if (this.selected && !this.scene.items.some((i) => i.id === this.selected)) this.selected = null;
    // Don't rebuild the list under the user's cursor while they type in it.
    const active = document.activeElement;
    if (active && $('scene-list').contains(active) && active.tagName === 'INPUT') {
      for (const it of this.scene.items) if (it.id) this.updateItemFields(it.id, it);
      return;
    }
    this.render();
  }

  /** The item as the station last pushed it (edits build on that, not on a stale copy). */
  private latestItem(id: string, fallback: SceneItem): SceneItem {
    return this.localEdits.get(id) ?? this.scene.items.find((i) => i.id === id) ?? fallback;
  }

  private updateItem(id: string, item: SceneItem): void {
    const { id: _omit, ...body } = item as SceneItem & { id?: string };
    void _omit;
    this.localEdits.set(id, { ...item, id } as SceneItem);
    this.inFlight.set(id, (this.inFlight.get(id) ?? 0) + 1);
    void this.app.send({ type: 'scene_update', item_id: id, item: body }).then((r) => {
      const n = (this.inFlight.get(id) ?? 1) - 1;
      if (n > 0) this.inFlight.set(id, n); else this.inFlight.delete(id);
      // Refused: the station kept its item, and the next edit builds on that.
      if (!r.ok && n <= 0) this.localEdits.delete(id);
    });
  }

  private updateItemFields(id: string, item: SceneItem): void {
    const p = itemPosition(item);
    if (!p) return;
    ['x', 'y', 'z'].forEach((a, i) => {
      const el = document.querySelector<HTMLInputElement>(`[data-testid="scene-${a}-${id}"]`);
      if (el && document.activeElement !== el) el.value = p[i].toFixed(1);
    });
    const r = document.querySelector<HTMLInputElement>(`[data-testid="scene-radius-${id}"]`);
    if (r && item.kind === 'keep_out_sphere' && document.activeElement !== r) r.value = item.radius_mm.toFixed(1);
  }

  private render(): void {
    const box = $('scene-list');
    box.innerHTML = '';
    for (const it of this.scene.items) {
      const id = it.id ?? '?';
      const row = document.createElement('div');
      row.className = 'scene-item' + (id === this.selected ? ' selected' : '');
      row.dataset.testid = `scene-item-${id}`;
      const head = document.createElement('div');
      head.className = 'row';
      const name = document.createElement('span');
      name.textContent = `${id}: ${itemLabel(it)}`;
      name.className = 'grow';
      const sel = document.createElement('button');
      sel.textContent = id === this.selected ? 'dragging' : 'drag';
      sel.title = 'Attach the 3D gizmo to this item';
      sel.dataset.testid = `scene-select-${id}`;
      sel.onclick = () => this.select(id);
      const del = document.createElement('button');
      del.textContent = '✕';
      del.title = 'Delete this item';
      del.dataset.testid = `scene-delete-${id}`;
      del.onclick = () => void this.app.send({ type: 'scene_remove', item_id: id });
      head.append(name, sel, del);
      row.appendChild(head);
      const p = itemPosition(it);
      if (p && it.kind !== 'keep_out_box' && it.kind !== 'keep_in_box' && it.kind !== 'keep_out_mesh') {
        const fields = document.createElement('div');
        fields.className = 'row';
        ['x', 'y', 'z'].forEach((a, i) => {
          fields.append(numberInput(`scene-${a}-${id}`, p[i], `${a} (mm)`, (v) => {
            const cur = this.latestItem(id, it);
            const q = itemPosition(cur)!; q[i] = v;
            if (cur.kind === 'keep_out_sphere' || cur.kind === 'keep_out_cylinder') this.updateItem(id, { ...cur, center_mm: q });
            else if (cur.kind === 'plane' || cur.kind === 'line') this.updateItem(id, { ...cur, point_mm: q });
            else if (cur.kind === 'object') this.updateItem(id, { ...cur, position_mm: q });
          }));
        });
        if (it.kind === 'keep_out_sphere') {
          const r = numberInput(`scene-radius-${id}`, it.radius_mm, 'radius (mm)', (v) => { const cur = this.latestItem(id, it); if (v > 0 && cur.kind === 'keep_out_sphere') this.updateItem(id, { ...cur, radius_mm: v }); });
          r.classList.add('radius');
          fields.append(r);
        }
        row.appendChild(fields);
      }
      box.appendChild(row);
    }
    if (!this.scene.items.length) box.innerHTML = '<div class="small">no items — “+ sphere” puts one beside the tool; drag it with the gizmo</div>';
  }
}

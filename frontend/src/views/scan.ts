import { get, post, wsUrl } from "../api";
import type { View } from "../app";
import { errorBox, go } from "../app";
import { fmt, h, replace, when } from "../dom";
import { LiveForcePlot } from "../plots";
import type { ForceModel, Page, Patient, Point3, RobotInfo, RobotPose, Scan, ScanPath, Telemetry } from "../types";
import { FINAL_SCAN_STATUSES } from "../types";
import { acceptsField, hasEndpoint, notYet } from "../capabilities";
import { CLINICAL_CAP_N, describeOptions, optionsQuery, parseOptions, SCALE_MAX, SCALE_MIN } from "../options";
import { liveViewSlot } from "./liveview";
import { reportSection } from "./report";

const PRESETS = ["phantom-b", "phantom-c", "forearm"];
const AXES = ["x", "y", "z"] as const;
/** The server's smallest step between two points across the surface (services.scan_points.MIN_SEPARATION_M). */
const MIN_SEPARATION_MM = 1;

/** The path the scan is sent with, or why it cannot start yet (``error``: something to correct). */
type PathCheck = { start_m: Point3; end_m: Point3 } | { message: string; error: boolean };

/** One point's inputs (mm, robot base frame) and its "use the probe's current position" button. */
function pointInputs(id: "start" | "end", label: string, onInput: () => void) {
  const inputs = AXES.map((axis) =>
    h("input", { id: `${id}-${axis}`, type: "number", step: "any", inputmode: "decimal", "aria-label": `${label} ${axis} (mm)` }));
  for (const input of inputs) input.addEventListener("input", onInput);
  const usePose = h("button", { type: "button", class: "btn btn-small", id: `${id}-from-probe` }, "Use the probe's current position");
  return {
    label,
    usePose,
    row: h("tr", {}, h("th", { scope: "row" }, label), inputs.map((input) => h("td", {}, input)), h("td", {}, usePose)),
    /** Show ``metres`` (null: empty, to be set by the clinician). */
    set(metres: number[] | null): void {
      inputs.forEach((input, k) => {
        input.value = metres ? String(Math.round(metres[k] * 1e5) / 100) : "";
      });
    },
    /** The point in metres, or null while a coordinate is empty or not a number. */
    read(): Point3 | null {
      const mm = inputs.map((input) => (input.value.trim() === "" ? NaN : Number(input.value)));
      return mm.every(Number.isFinite) ? [mm[0] / 1000, mm[1] / 1000, mm[2] / 1000] : null;
    },
  };
}

const mm = (metres: number) => fmt(metres * 1000, 1, "mm");
const box = (low: number[], high: number[]) => `${low.map((v) => fmt(v * 1000, 0)).join(", ")} .. ${high.map((v) => fmt(v * 1000, 0)).join(", ")} mm`;

/**
 * Step 1: the start and end points (issue 6: set or confirm them before motion), pre-filled with the robot's
 * default path (sim: the preset's), editable, each one settable from the probe's current pose. Null when the
 * server cannot take points yet.
 */
async function pathEditor(model: ForceModel, robot: HTMLSelectElement, preset: HTMLSelectElement, onChange: () => void) {
  const supported = await Promise.all([
    hasEndpoint("get", "/robots/{}/scan-path"), hasEndpoint("get", "/robots/{}/pose"), acceptsField("post", "/patients/{}/scans", "start_m"),
  ]);
  if (!supported.every(Boolean)) return null;
  let path: ScanPath | null = null;
  let loadError: unknown = null;
  const length = h("p", { id: "path-length" });
  const note = h("div", { id: "points-note", "aria-live": "polite" });
  const refresh = () => {
    const result = check();
    const s = start.read();
    const e = end.read();
    length.textContent = path === null ? "" : `Path ${s && e ? mm(Math.hypot(e[0] - s[0], e[1] - s[1], e[2] - s[2])) : "–"}`
      + ` (the model's demonstrations slid ${mm(path.model_path_length_m)}; at most ${mm(path.max_path_length_m)}).`;
    if (loadError !== null) note.replaceChildren(errorBox(loadError));
    else if ("message" in result) note.replaceChildren(h("p", { class: result.error ? "alert alert-error" : "muted small" }, result.message));
    else note.replaceChildren(h("p", { class: "muted small" }, path?.points_required
      ? "Check the points: the robot moves above the start point, then along the line to the end point."
      : "The simulated preset's path along the vein; edit the points to scan elsewhere."));
    onChange();
  };
  const start = pointInputs("start", "Start", refresh);
  const end = pointInputs("end", "End", refresh);
  const check = (): PathCheck => {
    if (path === null) return { message: loadError === null ? "Loading the robot's path…" : "No path: see the error above.", error: false };
    const s = start.read();
    const e = end.read();
    if (!s || !e) {
      return path.points_required
        ? { message: "Set the start and end points: hand-guide the probe to each one and press “Use the probe's current position”, or type them (mm, robot base frame).", error: false }
        : { message: "Every coordinate needs a number (mm).", error: true };
    }
    for (const [name, point] of [["start", s], ["end", e]] as const) {
      if (point.some((v, k) => v < path!.workspace_min_m[k] || v > path!.workspace_max_m[k])) {
        return { message: `The ${name} point lies outside the robot's workspace (${box(path.workspace_min_m, path.workspace_max_m)}).`, error: true };
      }
    }
    if (Math.hypot(e[0] - s[0], e[1] - s[1]) * 1000 < MIN_SEPARATION_MM) {
      return { message: `The end point must lie at least ${MIN_SEPARATION_MM} mm from the start across the surface: a scan needs a direction.`, error: true };
    }
    const travel = Math.hypot(e[0] - s[0], e[1] - s[1], e[2] - s[2]);
    if (travel > path.max_path_length_m) {
      return { message: `The path is ${mm(travel)}, longer than the model allows (${mm(path.max_path_length_m)}): bring the end point closer.`, error: true };
    }
    return { start_m: s, end_m: e };
  };
  // Changing the robot or the simulated patient starts again from its default path (frames differ per robot).
  const load = async () => {
    path = null;
    loadError = null;
    start.set(null);
    end.set(null);
    refresh();
    try {
      const query = new URLSearchParams({ model_id: model.id, sim_patient: preset.value });
      path = await get<ScanPath>(`/robots/${encodeURIComponent(robot.value)}/scan-path?${query}`);
      start.set(path.start_m);
      end.set(path.end_m);
    } catch (error) {
      loadError = error;
    }
    refresh();
  };
  const poseNote = h("p", { class: "muted small", id: "pose-note", "aria-live": "polite" });
  for (const point of [start, end]) {
    point.usePose.addEventListener("click", async () => {
      point.usePose.disabled = true;
      try {
        const query = new URLSearchParams({ sim_patient: preset.value });
        const pose = await get<RobotPose>(`/robots/${encodeURIComponent(robot.value)}/pose?${query}`);
        point.set(pose.position_m);
        poseNote.textContent = `${point.label} point ${pose.position_m.map((v) => fmt(v * 1000, 1)).join(", ")} mm, ${pose.source}.`;
      } catch (error) {
        poseNote.replaceChildren(errorBox(error));
      } finally {
        point.usePose.disabled = false;
      }
      refresh();
    });
  }
  robot.addEventListener("change", () => void load());
  preset.addEventListener("change", () => void load());
  await load();
  const element = h("div", {},
    h("table", { class: "table", id: "scan-points" },
      h("thead", {}, h("tr", {}, h("th", {}, "Point"), AXES.map((axis) => h("th", {}, `${axis} (mm)`)), h("th", {}, ""))),
      h("tbody", {}, start.row, end.row)),
    h("p", { class: "muted small" }, "Robot base frame, millimetres. Freedrive the probe to a point, then take its position."),
    length, note, poseNote);
  return { element, check };
}

export const scanSetupView: View = async ({ params, query, main }) => {
  const [modelId] = params;
  const canShape = (await Promise.all(["cap_n", "compression_scale"].map((f) => acceptsField("post", "/patients/{}/scans", f)))).every(Boolean);
  const initial = parseOptions(query);
  const capN = h("input", { id: "scan-cap-n", type: "number", min: "1", max: String(CLINICAL_CAP_N), step: "0.5", placeholder: "none",
    value: typeof initial === "string" || initial.capN === null ? "" : String(initial.capN) });
  const scale = h("input", { id: "scan-compression-scale", type: "number", min: String(SCALE_MIN), max: String(SCALE_MAX), step: "0.05",
    value: typeof initial === "string" ? "1" : String(initial.compressionScale) });
  const reviewLink = h("a", { href: `#/models/${modelId}`, class: "small", id: "review-profile" }, "Review the resulting profile");
  const optionsNote = h("p", { class: "muted small", id: "scan-options-note", "aria-live": "polite" });
  const model = await get<ForceModel>(`/models/${modelId}`);
  const patient = await get<Patient>(`/patients/${model.patient_id}`);
  const robots = (await hasEndpoint("get", "/robots"))
    ? (await get<Page<RobotInfo>>("/robots")).data
    : [{ name: "sim", simulated: true, busy_with: null }];
  const status = h("div", { "aria-live": "polite" });
  const robot = h("select", { id: "robot" }, robots.map((r) =>
    h("option", { value: r.name }, `${r.simulated ? "Simulated UR5e" : r.name.toUpperCase()}${r.busy_with ? ` (busy: ${r.busy_with})` : ""}`)));
  const preset = h("select", { id: "sim-patient" }, PRESETS.map((p) => h("option", { value: p }, p)));
  const thrombus = h("input", { id: "sim-thrombus", placeholder: "e.g. 40:15", pattern: "[0-9.]+:[0-9.]+" });
  const controller = h("input", { id: "controller", value: "kmp", pattern: "kmp|constant:[0-9.]+|step:[0-9.]+:[0-9.]+" });
  const confirm = h("input", { id: "confirm", type: "checkbox", required: true });
  const start = h("button", { class: "btn btn-primary btn-big", type: "submit", id: "start-scan", disabled: true }, "Start robot scan");
  const simOnly = [h("div", {}, h("label", { for: "sim-patient" }, "Simulated patient"), preset),
    h("div", {}, h("label", { for: "sim-thrombus" }, "Thrombus at:length (mm)"), thrombus)];
  // Options the server cannot apply must not be dropped silently: the scan would press harder than reviewed.
  const currentOptions = () => parseOptions(new URLSearchParams({ cap_n: capN.value, compression_scale: scale.value }));
  let path: Awaited<ReturnType<typeof pathEditor>> = null;
  const refresh = () => {
    const o = currentOptions();
    const shaped = typeof o !== "string" && (o.capN !== null || o.compressionScale !== 1);
    const blocked = typeof o === "string" || (shaped && !canShape);
    optionsNote.textContent = typeof o === "string" ? o
      : shaped && !canShape ? `${notYet("Capping or scaling the force of a scan")} Clear the options to scan with the model's own profile.`
      : `The scan follows the reviewed profile with ${describeOptions(o)}.`;
    optionsNote.className = blocked ? "alert alert-error" : "muted small";
    if (typeof o !== "string") reviewLink.href = `#/models/${modelId}?${optionsQuery(o)}`;
    const simulated = robots.find((r) => r.name === robot.value)?.simulated ?? true;
    for (const field of simOnly) field.hidden = !simulated;
    const pathReady = path === null || !("message" in path.check());
    start.disabled = !confirm.checked || blocked || !pathReady;
  };
  confirm.addEventListener("change", refresh);
  capN.addEventListener("input", refresh);
  scale.addEventListener("input", refresh);
  robot.addEventListener("change", refresh);
  path = await pathEditor(model, robot, preset, refresh);
  refresh();
  const length = typeof model.metrics.path_length_m === "number" ? model.metrics.path_length_m * 1000 : null;
  const describePath = h("p", {}, `The robot follows the model's reference path: from the recorded start point along the vein for ${fmt(length, 0, "mm")}, `,
    `about ${fmt(model.metrics.duration_s, 0, "s")}, pressing at ${model.metrics.compression_sites ?? "–"} compression sites.`);
  const form = h(
    "form",
    {
      class: "card",
      onsubmit: async (event: Event) => {
        event.preventDefault();
        status.replaceChildren();
        try {
          const o = currentOptions();
          if (typeof o === "string") throw new Error(o);
          const shaping = canShape ? { cap_n: o.capN, compression_scale: o.compressionScale } : {};
          const points = path?.check();
          if (points && "message" in points) throw new Error(points.message);
          const scan = await post<Scan>(`/patients/${patient.id}/scans`, {
            model_id: model.id, robot: robot.value, controller: controller.value.trim() || "kmp",
            sim_patient: preset.value, sim_thrombus: thrombus.value.trim() || null, ...shaping, ...(points ?? {}),
          });
          go(`#/scans/${scan.id}`);
        } catch (error) {
          status.append(errorBox(error));
        }
      },
    },
    h("h2", {}, "1 · Start and end points"),
    h("div", { class: "grid3" }, h("div", {}, h("label", { for: "robot" }, "Robot"), robot), simOnly[0]),
    path === null ? describePath : path.element,
    h("h2", {}, "2 · Controller"),
    h("div", { class: "grid3" }, simOnly[1], h("div", {}, h("label", { for: "controller" }, "Force controller"), controller)),
    h("h2", {}, "3 · Force options (from the model review)"),
    h("div", { class: "grid3" },
      h("div", {}, h("label", { for: "scan-cap-n" }, "Force cap (N, empty: none)"), capN),
      h("div", {}, h("label", { for: "scan-compression-scale" }, "Compression scale"), scale),
      h("div", {}, reviewLink)),
    optionsNote,
    h("h2", {}, "4 · Confirm before motion"),
    h("label", { class: "check" }, confirm, " The start and end points are right, the probe is on the start point or clear of the patient, the patient knows the robot will move, and the area is clear."),
    status,
    start,
  );
  replace(
    main,
    h("p", { class: "crumbs" }, h("a", { href: "#/patients" }, "Patients"), " / ", h("a", { href: `#/patients/${patient.id}` }, patient.code), " / ",
      h("a", { href: `#/models/${model.id}` }, "model"), " / scan"),
    h("h1", {}, `Follow-up scan · ${patient.code}`),
    form,
  );
};

/** The live panel of a running scan: robot state, STOP, progress, ultrasound and force, from the telemetry socket. */
function liveScan(scan: Scan, main: HTMLElement, onFinal: () => void): () => void {
  const state = h("div", { class: "robot-state state-running", id: "robot-state", role: "status" },
    scan.status === "running" ? "Robot moving" : "Robot starting…");
  const stop = h("button", { class: "btn-stop", type: "button", id: "stop", "aria-keyshortcuts": "Escape" }, "STOP");
  const progress = h("progress", { id: "progress", max: "1", value: String(scan.progress) });
  const readout = h("div", { class: "readout", id: "readout" }, "waiting for telemetry…");
  const image = h("img", { id: "ultrasound", alt: "Live ultrasound image", width: 320, height: 320 });
  const plotBox = h("div", { class: "plot", id: "force-plot" });
  const liveSlot = h("div", { id: "live-slot" });
  const bar = h("div", { class: "stopbar" }, state, h("div", { class: "grow" }, h("label", { for: "progress" }, "Progress"), progress), stop);
  replace(
    main,
    bar,
    h("h1", {}, "Follow-up scan in progress"),
    h("p", { class: "muted" }, "Press STOP (or Escape) to abort: the robot stops and retracts."),
    h("div", { class: "live" }, h("section", { class: "card" }, h("h2", {}, "Ultrasound"), image),
      h("section", { class: "card grow" }, h("h2", {}, "Contact force"), plotBox, readout)),
    liveSlot,
  );
  liveViewSlot(liveSlot, true);
  const plot = new LiveForcePlot(plotBox);
  const stats = { images: 0, states: 0 };
  // Read by the browser tests and benchmarks/ui.py (frames shown, states received, plot redraws).
  (window as unknown as { sonoreproLive: unknown }).sonoreproLive = { stats, plot };
  let stopped = false;
  const abort = async () => {
    if (stopped) return;
    stopped = true;
    stop.disabled = true;
    state.className = "robot-state state-stopping";
    state.textContent = "Stopping…";
    try {
      await post(`/scans/${scan.id}/abort`, { reason: "stop pressed in the live view" });
    } catch (error) {
      stopped = false;
      stop.disabled = false;
      main.prepend(errorBox(error));
    }
  };
  stop.addEventListener("click", () => void abort());
  const onKey = (event: KeyboardEvent) => {
    if (event.key === "Escape") void abort();
  };
  document.addEventListener("keydown", onKey);
  const socket = new WebSocket(wsUrl(`/scans/${scan.id}/telemetry`));
  socket.onmessage = (event) => {
    const message = JSON.parse(String(event.data)) as Telemetry;
    if (message.type === "state") {
      stats.states += 1;
      const f = message.contact_force_n ?? null;
      plot.push(message.t_s ?? 0, f, message.target_force_n ?? null, message.target_std_n ?? null);
      if (typeof message.progress === "number") progress.value = message.progress;
      readout.textContent = `measured ${fmt(f, 1, "N")} · target ${fmt(message.target_force_n, 1, "N")} ± ${fmt(
        2 * (message.target_std_n ?? NaN), 1, "N")} · progress ${fmt(100 * (message.progress ?? NaN), 0, "%")}`;
    } else if (message.type === "image") {
      stats.images += 1;
      // A data: URL per frame: nothing to revoke, and a frame still decoding is simply replaced by the next.
      image.src = `data:image/jpeg;base64,${message.jpeg_base64}`;
    } else if (message.type === "status") {
      if (FINAL_SCAN_STATUSES.has(message.status)) {
        state.className = "robot-state state-stopped";
        state.textContent = `Robot stopped · scan ${message.status}`;
        stop.disabled = true; // nothing left to stop
        onFinal();
      } else {
        state.textContent = `Robot ${message.status === "running" ? "moving" : message.status}`;
      }
    }
  };
  socket.onclose = () => onFinal(); // the server closes after the final status; the page re-reads the scan
  return () => {
    document.removeEventListener("keydown", onKey);
    socket.onclose = null;
    socket.close();
  };
}

export const scanView: View = async ({ user, params, main }) => {
  const [scanId] = params;
  let closeLive: (() => void) | null = null;
  let timer = 0;
  // Metrics are written a moment after the scan ends: poll until the scan reads final, then show the report.
  const poll = () => {
    window.clearTimeout(timer);
    timer = window.setTimeout(() => void show().catch((e) => main.prepend(errorBox(e))), 700);
  };
  const show = async (): Promise<void> => {
    const scan = await get<Scan>(`/scans/${scanId}`);
    if (!FINAL_SCAN_STATUSES.has(scan.status)) {
      if (!closeLive) closeLive = liveScan(scan, main, poll);
      else poll();
      return;
    }
    closeLive?.();
    closeLive = null;
    const patient = await get<Patient>(`/patients/${scan.patient_id}`);
    replace(
      main,
      h("p", { class: "crumbs" }, h("a", { href: "#/patients" }, "Patients"), " / ", h("a", { href: `#/patients/${patient.id}` }, patient.code), " / scan report"),
      h("div", { class: "robot-state state-stopped", role: "status" }, `Robot stopped · scan ${scan.status} ${when(scan.finished_at)}`),
      await reportSection(scan, patient, user.role),
    );
  };
  await show();
  return () => {
    window.clearTimeout(timer);
    closeLive?.();
  };
};


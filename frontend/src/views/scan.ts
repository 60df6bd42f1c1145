import { get, post, wsUrl } from "../api";
import type { View } from "../app";
import { errorBox, go } from "../app";
import { fmt, h, replace, when } from "../dom";
import { LiveForcePlot } from "../plots";
import type { ForceModel, Patient, Scan, Telemetry } from "../types";
import { FINAL_SCAN_STATUSES } from "../types";
import { acceptsField, notYet } from "../capabilities";
import { CLINICAL_CAP_N, describeOptions, optionsQuery, parseOptions, SCALE_MAX, SCALE_MIN } from "../options";
import { liveViewPanel } from "./liveview";
import { reportSection } from "./report";

const PRESETS = ["phantom-b", "phantom-c", "forearm"];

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
  const status = h("div", { "aria-live": "polite" });
  const preset = h("select", { id: "sim-patient" }, PRESETS.map((p) => h("option", { value: p }, p)));
  const thrombus = h("input", { id: "sim-thrombus", placeholder: "e.g. 40:15", pattern: "[0-9.]+:[0-9.]+" });
  const controller = h("input", { id: "controller", value: "kmp", pattern: "kmp|constant:[0-9.]+|step:[0-9.]+:[0-9.]+" });
  const confirm = h("input", { id: "confirm", type: "checkbox", required: true });
  const start = h("button", { class: "btn btn-primary btn-big", type: "submit", id: "start-scan", disabled: true }, "Start robot scan");
  // Options the server cannot apply must not be dropped silently: the scan would press harder than reviewed.
  const currentOptions = () => parseOptions(new URLSearchParams({ cap_n: capN.value, compression_scale: scale.value }));
  const refresh = () => {
    const o = currentOptions();
    const shaped = typeof o !== "string" && (o.capN !== null || o.compressionScale !== 1);
    const blocked = typeof o === "string" || (shaped && !canShape);
    optionsNote.textContent = typeof o === "string" ? o
      : shaped && !canShape ? `${notYet("Capping or scaling the force of a scan")} Clear the options to scan with the model's own profile.`
      : `The scan follows the reviewed profile with ${describeOptions(o)}.`;
    optionsNote.className = blocked ? "alert alert-error" : "muted small";
    if (typeof o !== "string") reviewLink.href = `#/models/${modelId}?${optionsQuery(o)}`;
    start.disabled = !confirm.checked || blocked;
  };
  confirm.addEventListener("change", refresh);
  capN.addEventListener("input", refresh);
  scale.addEventListener("input", refresh);
  refresh();
  const length = typeof model.metrics.path_length_m === "number" ? model.metrics.path_length_m * 1000 : null;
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
          const scan = await post<Scan>(`/patients/${patient.id}/scans`, {
            model_id: model.id, robot: "sim", controller: controller.value.trim() || "kmp",
            sim_patient: preset.value, sim_thrombus: thrombus.value.trim() || null, ...shaping,
          });
          go(`#/scans/${scan.id}`);
        } catch (error) {
          status.append(errorBox(error));
        }
      },
    },
    h("h2", {}, "1 · Start and end points"),
    h("p", {}, `The robot follows the model's reference path: from the recorded start point along the vein for ${fmt(length, 0, "mm")}, `,
      `about ${fmt(model.metrics.duration_s, 0, "s")}, stopping at ${model.metrics.pauses ?? 0} compression sites.`),
    h("h2", {}, "2 · Robot and controller"),
    h("div", { class: "grid3" },
      h("div", {}, h("label", { for: "sim-patient" }, "Simulated patient"), preset),
      h("div", {}, h("label", { for: "sim-thrombus" }, "Thrombus at:length (mm)"), thrombus),
      h("div", {}, h("label", { for: "controller" }, "Force controller"), controller)),
    h("h2", {}, "3 · Force options (from the model review)"),
    h("div", { class: "grid3" },
      h("div", {}, h("label", { for: "scan-cap-n" }, "Force cap (N, empty: none)"), capN),
      h("div", {}, h("label", { for: "scan-compression-scale" }, "Compression scale"), scale),
      h("div", {}, reviewLink)),
    optionsNote,
    h("h2", {}, "4 · Confirm before motion"),
    h("label", { class: "check" }, confirm, " The probe is on the start point, the patient knows the robot will move, and the area is clear."),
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
  void liveViewPanel().then((panel) => liveSlot.replaceChildren(panel));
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


import uPlot from "uplot";
import { get } from "../api";
import type { View } from "../app";
import { fmt, h, pill, replace, when } from "../dom";
import type { AuditEntry, Page, Patient, Scan, User } from "../types";

type Figure = "force_rmse_mean" | "psnr" | "zncc";
const FIGURES: [Figure, string][] = [["force_rmse_mean", "Force RMSE (N)"], ["psnr", "PSNR (dB)"], ["zncc", "ZNCC"]];

/** One scatter plot per figure: each completed scan at its date, one colour per patient. */
function metricsPlot(parent: HTMLElement, figure: Figure, label: string, byPatient: Map<string, Scan[]>): void {
  const scans = [...byPatient.values()].flat().filter((s) => typeof s.metrics[figure] === "number");
  if (scans.length === 0) {
    parent.append(h("p", { class: "muted" }, `${label}: no completed scan with this figure yet.`));
    return;
  }
  const times = [...new Set(scans.map((s) => Date.parse(s.created_at) / 1000))].sort((a, b) => a - b);
  const palette = ["#0b5cad", "#b35c00", "#2e7d32", "#7b1fa2", "#c62828", "#00838f"];
  const series: uPlot.Series[] = [{}];
  const data: (number | null)[][] = [times];
  [...byPatient.entries()].forEach(([code, list], i) => {
    const column = times.map((t) => {
      const s = list.find((x) => Date.parse(x.created_at) / 1000 === t);
      const v = s?.metrics[figure];
      return typeof v === "number" ? v : null;
    });
    series.push({ label: code, stroke: palette[i % palette.length], width: 0, points: { show: true, size: 8, fill: palette[i % palette.length] } });
    data.push(column);
  });
  const box = h("div", { class: "plot" });
  parent.append(h("h3", {}, label), box);
  // A day either side, so one scan or one day of scans still gets a readable time axis.
  const range: uPlot.Range.MinMax = [times[0] - 86_400, times[times.length - 1] + 86_400];
  new uPlot(
    { width: Math.max(320, box.clientWidth || 560), height: 200, series, axes: [{}, { label }], scales: { x: { range } } },
    data as uPlot.AlignedData,
    box,
  );
}

export const adminView: View = async ({ main }) => {
  const [users, audit, patients] = await Promise.all([
    get<Page<User>>("/users?limit=200"),
    get<Page<AuditEntry>>("/audit?limit=50"),
    get<Page<Patient>>("/patients?limit=200"),
  ]);
  const byPatient = new Map<string, Scan[]>();
  for (const p of patients.data) {
    const scans = await get<Page<Scan>>(`/patients/${p.id}/scans?limit=200`);
    byPatient.set(p.code, scans.data.filter((s) => s.status === "completed"));
  }
  const plots = h("div", { id: "metrics-plots" });
  const completed = [...byPatient.values()].flat();
  replace(
    main,
    h("h1", {}, "Administration"),
    h(
      "section",
      { class: "card" },
      h("h2", {}, "Session metrics across patients"),
      h("p", { class: "muted small" }, `${completed.length} completed scans over ${patients.count} patients.`),
      h("table", { class: "table", id: "metrics-table" },
        h("thead", {}, h("tr", {}, h("th", {}, "Patient"), h("th", {}, "Scans"), ...FIGURES.map(([, l]) => h("th", {}, `mean ${l}`)))),
        h("tbody", {}, [...byPatient.entries()].map(([code, list]) => h("tr", {}, h("td", {}, code), h("td", {}, String(list.length)),
          ...FIGURES.map(([f]) => {
            const values = list.map((s) => s.metrics[f]).filter((v): v is number => typeof v === "number");
            return h("td", {}, values.length ? fmt(values.reduce((a, b) => a + b, 0) / values.length, 2) : "–");
          }))))),
      plots,
    ),
    h(
      "div",
      {},
      h("section", { class: "card" }, h("h2", {}, "Users and roles"),
        h("table", { class: "table", id: "users" },
          h("thead", {}, h("tr", {}, h("th", {}, "User"), h("th", {}, "Role"), h("th", {}, "Active"), h("th", {}, "Since"))),
          h("tbody", {}, users.data.map((u) => h("tr", {}, h("td", {}, u.username), h("td", {}, u.role),
            h("td", {}, u.active ? "yes" : pill("inactive")), h("td", {}, when(u.created_at))))))),
      h("section", { class: "card" }, h("h2", {}, `Audit trail (latest ${audit.data.length} of ${audit.count})`),
        h("table", { class: "table small", id: "audit" },
          h("thead", {}, h("tr", {}, h("th", {}, "#"), h("th", {}, "When"), h("th", {}, "Who"), h("th", {}, "What"))),
          h("tbody", {}, audit.data.map((e) => h("tr", {}, h("td", { class: "nowrap" }, String(e.seq)), h("td", { class: "nowrap" }, new Date(e.at).toLocaleString(undefined, { dateStyle: "short", timeStyle: "medium" })), h("td", { class: "nowrap" }, e.actor_name),
            h("td", {}, `${e.action} ${e.object_type}${e.reason ? ` (${e.reason})` : ""}`)))))),
    ),
  );
  for (const [figure, label] of FIGURES) metricsPlot(plots, figure, label, byPatient);
};

// The replay options a clinician sets on the model page and carries into the follow-up scan (ui_api.md 2-3).

/** The server's clinical force cap (settings.CLINICAL_FORCE_CAP_N): a cap may lower it, never raise it. */
export const CLINICAL_CAP_N = 35;
export const SCALE_MIN = 0.2;
export const SCALE_MAX = 1.5;

export interface ReplayOptions {
  capN: number | null;
  compressionScale: number;
}

/** The options from a query string, or a message saying which one is out of range. */
export function parseOptions(query: URLSearchParams): ReplayOptions | string {
  const capText = query.get("cap_n")?.trim() ?? "";
  const scaleText = query.get("compression_scale")?.trim() ?? "";
  const capN = capText === "" ? null : Number(capText);
  const compressionScale = scaleText === "" ? 1 : Number(scaleText);
  if (capN !== null && !(Number.isFinite(capN) && capN > 0 && capN <= CLINICAL_CAP_N)) {
    return `The force cap must be above 0 N and at most ${CLINICAL_CAP_N} N (it was ${capText}).`;
  }
  if (!(Number.isFinite(compressionScale) && compressionScale >= SCALE_MIN && compressionScale <= SCALE_MAX)) {
    return `The compression scale must be between ${SCALE_MIN} and ${SCALE_MAX} (it was ${scaleText}).`;
  }
  return { capN, compressionScale };
}

export function optionsQuery(o: ReplayOptions): string {
  const q = new URLSearchParams();
  if (o.capN !== null) q.set("cap_n", String(o.capN));
  q.set("compression_scale", String(o.compressionScale));
  return q.toString();
}

export function describeOptions(o: ReplayOptions): string {
  const cap = o.capN === null ? "no extra force cap" : `force capped at ${o.capN} N`;
  return `${cap}, compression ×${o.compressionScale.toFixed(2)}`;
}

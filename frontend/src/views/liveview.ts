// The 3D live view (viser, through the server's authenticated proxy at /api/v1/live/) embedded in a page.

import { h } from "../dom";

const LIVE_URL = "/api/v1/live/";

let answer: Promise<boolean | "absent"> | null = null;

/** Whether the proxy answers and lets this origin frame it (frame-ancestors 'self'), read from its headers once
 * per page load (the server's policy does not change while it runs). */
function embeddable(): Promise<boolean | "absent"> {
  answer ??= (async () => {
    try {
      const response = await fetch(LIVE_URL, { credentials: "same-origin", headers: { Accept: "text/html" } });
      await response.arrayBuffer(); // read to the end: a request left half-read is reported as failed
      if (!response.ok) return "absent";
      const csp = response.headers.get("content-security-policy") ?? "";
      const xfo = (response.headers.get("x-frame-options") ?? "").toUpperCase();
      return /frame-ancestors[^;]*'self'/.test(csp) && xfo !== "DENY";
    } catch {
      return "absent";
    }
  })();
  return answer;
}

/** A card with the embedded scene, or a note and a link to open it in its own tab when it cannot be framed. */
export async function liveViewPanel(): Promise<HTMLElement> {
  const card = h("section", { class: "card", id: "live-3d" }, h("h2", {}, "3D live view"));
  const open = h("a", { href: LIVE_URL, target: "_blank", rel: "noopener" }, "Open the 3D live view in its own tab");
  const state = await embeddable();
  if (state === true) {
    card.append(h("iframe", { src: LIVE_URL, title: "3D live view of the robot, probe and planned path", id: "live-frame", loading: "lazy" }), h("p", { class: "small" }, open));
  } else {
    card.append(h("p", { class: "notice", role: "note", id: "live-unavailable" },
      state === "absent" ? "The 3D live view is not running on this server. " : "This server does not yet allow the 3D live view inside the page. ",
      state === "absent" ? null : open));
  }
  return card;
}

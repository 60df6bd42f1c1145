import { get, post } from "../api";
import type { View } from "../app";
import { errorBox, go } from "../app";
import { fmt, h, replace, when } from "../dom";
import type { Page, Patient } from "../types";

export const patientsView: View = async ({ user, main }) => {
  const clinical = user.role !== "admin";
  const list = h("div", { id: "patient-list" });
  const search = h("input", {
    id: "search", type: "search", placeholder: "Search by pseudonym code", "aria-label": "Search patients",
    autocomplete: "off",
  });
  let timer = 0;

  async function load(): Promise<void> {
    const q = search.value.trim();
    try {
      const page = await get<Page<Patient>>(`/patients?limit=200${q ? `&code=${encodeURIComponent(q)}` : ""}`);
      replace(
        list,
        page.data.length === 0
          ? h("p", { class: "muted" }, q ? `No patient code starts with “${q}”.` : "No patients yet.")
          : h(
              "table",
              { class: "table" },
              h("thead", {}, h("tr", {}, h("th", {}, "Code"), h("th", {}, "Limb"), h("th", {}, "BMI"), h("th", {}, "Created"))),
              h(
                "tbody",
                {},
                page.data.map((p) =>
                  h(
                    "tr",
                    {},
                    h("td", {}, h("a", { href: `#/patients/${p.id}`, class: "strong" }, p.code)),
                    h("td", {}, p.limb ?? "–"),
                    h("td", {}, fmt(p.bmi, 1)),
                    h("td", {}, when(p.created_at)),
                  ),
                ),
              ),
            ),
        h("p", { class: "muted small" }, `${page.count} patient${page.count === 1 ? "" : "s"}`),
      );
    } catch (error) {
      replace(list, errorBox(error));
    }
  }
  search.addEventListener("input", () => {
    window.clearTimeout(timer);
    timer = window.setTimeout(() => void load(), 200);
  });

  const createStatus = h("div", { "aria-live": "polite" });
  const code = h("input", { id: "new-code", name: "code", required: true, pattern: "[A-Za-z0-9][A-Za-z0-9._\\-]{2,63}" });
  const limb = h(
    "select",
    { id: "new-limb", name: "limb" },
    h("option", { value: "" }, "–"),
    ...["left-leg", "right-leg", "left-arm", "right-arm", "phantom"].map((l) => h("option", { value: l }, l)),
  );
  const bmi = h("input", { id: "new-bmi", name: "bmi", type: "number", step: "0.1", min: "6", max: "99" });
  const createForm = h(
    "form",
    {
      class: "card",
      onsubmit: async (event: Event) => {
        event.preventDefault();
        createStatus.replaceChildren();
        try {
          const patient = await post<Patient>("/patients", {
            code: code.value.trim(),
            limb: limb.value || null,
            bmi: bmi.value ? Number(bmi.value) : null,
          });
          go(`#/patients/${patient.id}`);
        } catch (error) {
          createStatus.append(errorBox(error));
        }
      },
    },
    h("h2", {}, "New patient"),
    h("p", { class: "muted small" }, "A pseudonymous code only; identifying data is kept apart."),
    h("div", { class: "grid3" },
      h("div", {}, h("label", { for: "new-code" }, "Code"), code),
      h("div", {}, h("label", { for: "new-limb" }, "Limb"), limb),
      h("div", {}, h("label", { for: "new-bmi" }, "BMI"), bmi),
    ),
    createStatus,
    h("button", { class: "btn btn-primary", type: "submit" }, "Create patient"),
  );

  replace(
    main,
    h("h1", {}, "Patients"),
    h("div", { class: clinical ? "split" : "" }, h("section", { class: "card" }, search, list), clinical && createForm),
  );
  // Focus before the list loads: focusing after it would pull the caret out of a field the user is already in.
  search.focus();
  await load();
};

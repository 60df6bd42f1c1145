// Which optional endpoints this server offers, read once from its OpenAPI document. The UI asks before it calls
// an endpoint that may not be deployed yet, so an older server shows a clear message instead of a failed request
// (a 404 would also be logged as a console error, which the bedside UI must never produce).

import { get } from "./api";

interface OpenApi {
  paths?: Record<string, Record<string, { requestBody?: { content?: Record<string, { schema?: Schema }> } }>>;
  components?: { schemas?: Record<string, Schema> };
}
interface Schema {
  $ref?: string;
  properties?: Record<string, unknown>;
}

let document_: Promise<OpenApi> | null = null;

function load(): Promise<OpenApi> {
  document_ ??= get<OpenApi>("/openapi.json").catch(() => ({}));
  return document_;
}

/** "/api/v1/models/{model_id}/profile" and "/models/{id}/profile" are the same route. */
function normalise(path: string): string {
  return path.replace(/^\/api\/v1(?=\/)/, "").replace(/\{[^}]*\}/g, "{}");
}

function operation(api: OpenApi, method: string, path: string) {
  const wanted = normalise(path);
  for (const [key, ops] of Object.entries(api.paths ?? {})) {
    if (normalise(key) === wanted) return ops[method.toLowerCase()];
  }
  return undefined;
}

/** Whether the server has ``method path`` (path relative to /api/v1, parameters in braces). */
export async function hasEndpoint(method: string, path: string): Promise<boolean> {
  return operation(await load(), method, path) !== undefined;
}

/** Whether the JSON body of ``method path`` declares ``field`` (so sending it will not be refused). */
export async function acceptsField(method: string, path: string, field: string): Promise<boolean> {
  const api = await load();
  let schema = operation(api, method, path)?.requestBody?.content?.["application/json"]?.schema;
  if (schema?.$ref) schema = api.components?.schemas?.[schema.$ref.split("/").pop() ?? ""];
  return Boolean(schema?.properties && field in schema.properties);
}

/** The message shown where a feature waits for a server update. */
export function notYet(what: string): string {
  return `${what} is not available on this server version yet; the rest of this page works as before.`;
}

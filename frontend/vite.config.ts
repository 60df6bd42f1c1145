import { defineConfig } from "vite";

// Everything is bundled into dist/ (no CDN): hospital networks are closed. The server serves dist/ at "/".
export default defineConfig({
  base: "/",
  build: { outDir: "dist", emptyOutDir: true, sourcemap: false, assetsInlineLimit: 0, target: "es2022" },
  server: { host: "127.0.0.1", proxy: { "/api": { target: "http://127.0.0.1:8000", ws: true } } },
});

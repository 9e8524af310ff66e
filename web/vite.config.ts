import { defineConfig } from 'vite';

// The station serves dist/ itself (telearm run --web-dir); relative asset paths keep the page
// working under any prefix. Everything is bundled: no CDN, no network fonts.
export default defineConfig({
  base: './',
  build: {
    outDir: 'dist',
    emptyOutDir: true,
    target: 'es2022',
    sourcemap: false,
    chunkSizeWarningLimit: 1200,
    assetsInlineLimit: 0,
  },
});

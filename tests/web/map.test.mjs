// The web map in a real headless browser: the page loads and goes live, a
// node appears after a delta is uploaded, a text search highlights it, and a
// screenshot is written. Run by the e2e test `web_map` (tests/e2e/web_map.rs),
// which starts the server and passes everything through the environment:
//
//   COGRAPH_URL          the server's REST base, e.g. http://127.0.0.1:40123
//   COGRAPH_DELTA        a JSON delta file to upload once the page is live
//   COGRAPH_ROBOT        the robot it belongs to
//   COGRAPH_SEARCH       words to search for; the hit must be a node of that robot
//   COGRAPH_SCREENSHOT   where to write the PNG
//   COGRAPH_CHROMIUM     the browser (default /usr/bin/chromium)
import { readFile, mkdir } from "node:fs/promises";
import { dirname } from "node:path";
import { chromium } from "playwright-core";

function need(name) {
  const v = process.env[name];
  if (!v) throw new Error(`${name} is not set`);
  return v;
}

const url = need("COGRAPH_URL");
const deltaFile = need("COGRAPH_DELTA");
const robot = need("COGRAPH_ROBOT");
const words = need("COGRAPH_SEARCH");
const screenshot = need("COGRAPH_SCREENSHOT");
const executablePath = process.env.COGRAPH_CHROMIUM || "/usr/bin/chromium";
const TIMEOUT = 30_000;

const browser = await chromium.launch({
  executablePath,
  headless: true,
  // The machines here have no internet: keep Chromium from calling out.
  args: [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
  ],
});
const problems = [];
try {
  const page = await browser.newPage({ viewport: { width: 1400, height: 860 } });
  page.on("pageerror", (e) => problems.push(`page error: ${e.message}`));
  page.on("console", (m) => {
    if (m.type() === "error") problems.push(`console error: ${m.text()}`);
  });
  // Nothing but the service itself may be asked for anything.
  page.on("request", (r) => {
    if (!r.url().startsWith(url)) problems.push(`request outside the service: ${r.url()}`);
  });

  await page.goto(url + "/", { waitUntil: "load" });
  await page.waitForSelector('#status[data-state="live"]', { timeout: TIMEOUT });
  // The snapshot that opens the change feed draws the map as it is.
  await page.waitForFunction(() => document.querySelectorAll("rect.node").length > 0, null, { timeout: TIMEOUT });
  const before = await page.locator(`rect.node[data-robots~="${robot}"]`).count();
  if (before !== 0) throw new Error(`${robot} has ${before} nodes on the page before its delta`);

  const delta = await readFile(deltaFile);
  const upload = await fetch(`${url}/v1/robots/${robot}/deltas`, {
    method: "POST",
    headers: { "content-type": "application/json" },
    body: delta,
  });
  if (!upload.ok) throw new Error(`upload answered ${upload.status}: ${await upload.text()}`);

  // The change feed brings the robot's nodes, without a reload.
  await page.waitForSelector(`rect.node[data-robots~="${robot}"]`, { timeout: TIMEOUT });
  await page.waitForSelector(`#robots tr[data-robot="${robot}"]`, { timeout: TIMEOUT });
  const after = await page.locator(`rect.node[data-robots~="${robot}"]`).count();

  await page.fill("#query", words);
  await page.press("#query", "Enter");
  await page.waitForSelector("rect.node.hit", { timeout: TIMEOUT });
  const hits = await page.$$eval("rect.node.hit", (rs) =>
    rs.map((r) => ({ id: r.dataset.nodeId, label: r.dataset.label, robots: r.dataset.robots })),
  );
  const found = hits.filter((h) => h.robots.split(" ").includes(robot));
  if (found.length === 0) throw new Error(`no highlighted node of ${robot}: ${JSON.stringify(hits)}`);
  const listed = await page.locator("#results li").count();
  if (listed === 0) throw new Error("the results list is empty");
  const rings = await page.locator("circle.ring").count();
  if (rings !== hits.length) throw new Error(`${rings} rings for ${hits.length} hits`);

  await mkdir(dirname(screenshot), { recursive: true });
  await page.screenshot({ path: screenshot });
  if (problems.length) throw new Error(problems.join("\n"));
  console.log(JSON.stringify({ nodes_of_robot: after, hits, screenshot }));
} finally {
  await browser.close();
}

"""The engineers' pages in a real headless Chromium (Debian's chromium + chromium-driver, driven
by selenium). Run by scripts/test-browser, which starts the service and sets
PDC_GAINS_URL, PDC_GAINS_TOKEN and BROWSER_ARTIFACTS.

Checks: the tables list and a table's page (its report image loads; it opens with the claim and
shows the guarantee's picture, two panels), the profiles list; the
design form with the token in sessionStorage only: an infeasible specification shows the 422's
failed conditions and nearest settings, one click applies one, the keyboard submits it and the
new table is shown and opens; the frontier plot of POST /v1/frontiers and its field-named 422; no request leaves the service's origin (Chromium's network log and the
pages' resource timing entries) and the CSP is never violated; labels, alt texts, lang; and
the read-only pages render their content with JavaScript disabled.

Exit status 0 when every check passes, 1 otherwise. Every wait is bounded.
"""

import json
import os
import signal
import sys
import time
import traceback
import urllib.error
import urllib.request

from selenium import webdriver
from selenium.common.exceptions import TimeoutException
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By
from selenium.webdriver.common.keys import Keys
from selenium.webdriver.support import expected_conditions as EC
from selenium.webdriver.support.ui import WebDriverWait

BASE = os.environ["PDC_GAINS_URL"].rstrip("/")
TOKEN = os.environ["PDC_GAINS_TOKEN"]
ARTIFACTS = os.environ.get("BROWSER_ARTIFACTS", "target/browser-artifacts")
ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")
SYNTHESIS_WAIT = 180  # seconds: a synthesis with its verification takes about 1-10 s here
PAGE_WAIT = 30


def log(line):
    print(f"browser: {line}", flush=True)


def fixture(rel):
    with open(os.path.join(ROOT, "fixtures", rel)) as f:
        return json.load(f)


def api(method, path, body=None):
    """A request to the JSON API with the token (the set-up: tables and a profile)."""
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(BASE + path, data=data, method=method)
    request.add_header("Authorization", "Bearer " + TOKEN)
    if data is not None:
        request.add_header("Content-Type", "application/json")
    try:
        with urllib.request.urlopen(request, timeout=SYNTHESIS_WAIT) as r:
            return r.status, json.loads(r.read() or b"null")
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read() or b"null")


def driver(javascript=True):
    options = webdriver.ChromeOptions()
    options.binary_location = "/usr/bin/chromium"
    for arg in ["--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1280,1600",
                "--disable-dev-shm-usage", "--no-first-run", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--disable-default-apps"]:
        options.add_argument(arg)
    if not javascript:
        options.add_argument("--blink-settings=scriptEnabled=false")
    options.set_capability("goog:loggingPrefs", {"performance": "ALL", "browser": "ALL"})
    d = webdriver.Chrome(service=Service(executable_path="/usr/bin/chromedriver"), options=options)
    d.set_page_load_timeout(PAGE_WAIT)
    d.set_script_timeout(PAGE_WAIT)
    return d


class Checks:
    def __init__(self):
        self.failures = 0
        self.urls = []  # every URL the browsers requested
        self.console = []

    def check(self, ok, what):
        if ok:
            log(f"PASS {what}")
        else:
            self.failures += 1
            log(f"FAIL {what}")

    def collect(self, d):
        """Drains Chromium's network log and console, plus this page's resource entries."""
        for entry in d.get_log("performance"):
            message = json.loads(entry["message"])["message"]
            if message.get("method") == "Network.requestWillBeSent":
                self.urls.append(message["params"]["request"]["url"])
        self.urls += d.execute_script(
            "return performance.getEntriesByType('resource').concat("
            "performance.getEntriesByType('navigation')).map(e => e.name)") or []
        self.console += [e["message"] for e in d.get_log("browser")]


def shot(d, name):
    path = os.path.join(ARTIFACTS, name)
    d.save_screenshot(path)
    log(f"screenshot {path}")


def wait(d, seconds, condition, what):
    try:
        return WebDriverWait(d, seconds).until(condition)
    except TimeoutException:
        raise AssertionError(f"timed out after {seconds} s waiting for {what}")


def open_page(d, path):
    d.get(BASE + path)
    wait(d, PAGE_WAIT, lambda d: d.execute_script("return document.readyState") == "complete", path)


def accessibility(c, d, page):
    unlabeled = d.execute_script(
        "return [...document.querySelectorAll('input, textarea, select')]"
        ".filter(e => e.type !== 'hidden' && e.labels.length === 0).map(e => e.id || e.name)")
    c.check(not unlabeled, f"{page}: every input has a label {unlabeled or ''}")
    no_alt = d.execute_script("return [...document.images].filter(i => !i.alt).map(i => i.src)")
    c.check(not no_alt, f"{page}: every image has an alt text {no_alt or ''}")
    c.check(d.execute_script("return document.documentElement.lang") == "en", f"{page}: lang=en")
    c.check(len(d.find_elements(By.TAG_NAME, "h1")) == 1, f"{page}: one h1")


def with_javascript(c):
    feasible = fixture("paper-feasible/request.json")
    wider = json.loads(json.dumps(feasible))
    wider["input_limit"]["sigma_squared"] = 14.0
    ids = []
    for spec in (feasible, wider):
        status, doc = api("POST", "/v1/gain-tables", spec)
        assert status in (200, 201), f"set-up: POST /v1/gain-tables answered {status}: {doc}"
        ids.append(doc["id"])
    status, _ = api("PUT", "/v1/profiles/robot-1", {"table_id": ids[0]})
    assert status in (200, 201), f"set-up: PUT /v1/profiles/robot-1 answered {status}"
    log(f"set-up: tables {ids}, profile robot-1")

    d = driver()
    try:
        open_page(d, "/")
        rows = d.find_elements(By.CSS_SELECTOR, "table.list tbody tr")
        c.check(len(rows) >= 2, f"the tables list shows the {len(rows)} tables")
        listed = {a.text for a in d.find_elements(By.CSS_SELECTOR, "table.list a")}
        c.check(set(ids) <= listed, "both tables made through the API are listed")
        accessibility(c, d, "/")
        shot(d, "01-tables.png")
        c.collect(d)

        d.find_element(By.LINK_TEXT, ids[0]).click()
        wait(d, PAGE_WAIT, EC.url_contains("/tables/" + ids[0]), "the table page")
        c.check(ids[0] in d.find_element(By.TAG_NAME, "h1").text, "the table page names its id")
        for heading in ["Downloads", "Specification", "Certificate margins", "Predictor",
                        "Verification by simulation"]:
            c.check(bool(d.find_elements(By.XPATH, f"//h2[normalize-space()='{heading}']")),
                    f"the table page has the section {heading}")
        c.check("lemma1_pairs" in d.page_source and "lemma3_pairs" in d.page_source,
                "the certificate margins list the LMI families")
        guarantee_picture(c, d, ids[0])
        loaded = wait(d, PAGE_WAIT, lambda d: d.execute_script(
            "const i = document.querySelector('img.report'); return i && i.complete && i.naturalWidth > 0"),
            "the report image")
        c.check(bool(loaded), "report.svg loads as an image")
        links = {a.text: a.get_attribute("href") for a in d.find_elements(By.CSS_SELECTOR, "ul.downloads a")}
        for label, suffix in [("Compact JWS (application/jose)", f"/tables/{ids[0]}/table.jws"),
                              ("ROS 2 parameter file (YAML)", "?format=ros2"),
                              ("C header", "?format=c-header")]:
            c.check(links.get(label, "").endswith(suffix), f"download link: {label}")
        jws = d.execute_async_script(
            "const done = arguments[arguments.length - 1];"
            "fetch(arguments[0]).then(r => r.text()).then(done, e => done(String(e)))",
            f"/tables/{ids[0]}/table.jws")
        c.check(jws.count(".") == 2 and len(jws) > 100, "the JWS download is a compact JWS")
        accessibility(c, d, "/tables/{id}")
        shot(d, "02-table.png")
        c.collect(d)

        open_page(d, "/profiles")
        c.check("robot-1" in d.find_element(By.CSS_SELECTOR, "table.list").text, "the profiles list shows robot-1")
        c.collect(d)

        d.find_element(By.LINK_TEXT, "Design a table").click()
        wait(d, PAGE_WAIT, EC.presence_of_element_located((By.ID, "design-form")), "the design form")
        accessibility(c, d, "/design")
        d.find_element(By.ID, "token").send_keys(TOKEN)
        storage = d.execute_script(
            "return [sessionStorage.getItem('pdc-gains-token'), localStorage.length, document.cookie]")
        c.check(storage == [TOKEN, 0, ""], "the token is in sessionStorage only (no localStorage, no cookie)")

        d.find_element(By.ID, "load-paper").click()
        spec = json.loads(d.find_element(By.ID, "specification").get_attribute("value"))
        c.check(spec["input_limit"]["sigma_squared"] == 5.0, "the paper's infeasible case is loaded")
        d.find_element(By.ID, "submit").click()
        wait(d, SYNTHESIS_WAIT, lambda d: d.find_elements(By.ID, "nearest") or d.find_elements(By.CSS_SELECTOR, "#result .problem"),
             "the 422 of the infeasible specification")
        c.check(bool(d.find_elements(By.CSS_SELECTOR, "#failed li")), "the 422 lists the failed conditions")
        apply = d.find_elements(By.ID, "apply-sigma_squared")
        c.check(bool(apply), "the nearest feasible sigma^2 is offered")
        shot(d, "03-infeasible.png")
        apply[0].click()
        spec = json.loads(d.find_element(By.ID, "specification").get_attribute("value"))
        nearest = spec["input_limit"]["sigma_squared"]
        c.check(nearest > 5.0 and bool(d.find_elements(By.ID, "applied")),
                f"one click applied the nearest sigma^2 = {nearest}")
        # The keyboard: the focus is on the submit button after applying; Enter submits.
        active = d.switch_to.active_element
        c.check(active.get_attribute("id") == "submit", "the focus moves to the submit button")
        active.send_keys(Keys.ENTER)
        link = wait(d, SYNTHESIS_WAIT, EC.presence_of_element_located((By.ID, "new-table")), "the new table")
        new_id = link.text
        c.check(new_id not in ids and len(new_id) == 32, f"the feasible specification made table {new_id}")
        shot(d, "04-created.png")

        d.find_element(By.ID, "frontier").click()
        wait(d, SYNTHESIS_WAIT, lambda d: d.find_elements(By.ID, "frontier-plot")
             or d.find_elements(By.ID, "frontier-missing")
             or d.find_elements(By.CSS_SELECTOR, "#frontier-result .problem"), "the frontier answer")
        c.check(not d.find_elements(By.ID, "frontier-missing"), "the service has POST /v1/frontiers")
        c.check(not d.find_elements(By.CSS_SELECTOR, "#frontier-result .problem"), "POST /v1/frontiers answered 200")
        plotted = wait(d, PAGE_WAIT, lambda d: d.execute_script(
            "const i = document.getElementById('frontier-plot'); return i && i.complete && i.naturalWidth > 0"),
            "the frontier image")
        c.check(bool(plotted), "the frontier SVG shows as an image (blob: URL)")
        points = d.find_elements(By.CSS_SELECTOR, "#frontier-result table tbody tr")
        c.check(len(points) == 12, f"the frontier lists its {len(points)} points")
        shot(d, "05-frontier.png")
        # A field-named 422: the form shows the field to blame.
        spec_box = d.find_element(By.ID, "specification")
        spec_box.clear()
        spec_box.send_keys('{"decay_rate": -1}')
        d.find_element(By.ID, "frontier").click()
        wait(d, PAGE_WAIT, lambda d: d.find_elements(By.CSS_SELECTOR, "#frontier-result .problem"), "the frontier's 422")
        shown = d.find_element(By.ID, "frontier-result").text
        c.check("422" in shown and "Field: specification" in shown, f"the frontier's 422 names the field ({shown!r})")
        c.collect(d)

        link = d.find_element(By.ID, "new-table")
        link.click()
        wait(d, PAGE_WAIT, EC.url_contains("/tables/" + new_id), "the new table's page")
        c.check(new_id in d.find_element(By.TAG_NAME, "h1").text, "the new table's page opens")
        c.collect(d)
        c.check(d.execute_script("return sessionStorage.getItem('pdc-gains-token')") == TOKEN,
                "the token stays for the tab's session")
    except Exception:
        shot(d, "failure-javascript.png")
        raise
    finally:
        d.quit()


def guarantee_picture(c, d, table_id):
    """The page opens with the table's claim (the first text after the h1) and shows the picture
    of the guarantee: two panels, each with the box, two ellipses and e(0), rendered visibly."""
    status, doc = api("GET", f"/v1/gain-tables/{table_id}")
    claim = doc["table"]["guarantee"]["claim"] if status == 200 else None
    first = d.execute_script(
        "const h = document.querySelector('main h1'); const n = h && h.nextElementSibling;"
        "return n ? n.innerText : null")
    c.check(bool(claim) and first is not None and claim in first,
            f"the claim is the first text after the title ({(first or '')[:80]!r})")
    c.check(bool(first) and first.startswith("LMIs proven; requested start NOT covered"),
            "the verdict heads the claim in plain words")
    svg = d.find_elements(By.CSS_SELECTOR, "svg.guarantee")
    c.check(len(svg) == 1 and svg[0].is_displayed(), "the guarantee picture is shown")
    if not svg:
        return
    d.execute_script("arguments[0].scrollIntoView()", svg[0])
    size = svg[0].size
    c.check(size["width"] > 300 and size["height"] > 150, f"the picture has a visible size {size}")
    c.check(svg[0].get_attribute("role") == "img" and bool(svg[0].find_elements(By.TAG_NAME, "title")),
            "the picture is an image with a title")
    panels = svg[0].find_elements(By.CSS_SELECTOR, "g.panel")
    c.check([p.get_attribute("data-plane") for p in panels] == ["x-y", "y-theta"], "both panels: x-y and y-theta")
    for p in panels:
        parts = {sel: p.find_elements(By.CSS_SELECTOR, sel)
                 for sel in ("rect.box", "path.covered", "path.start-level", "circle.e0")}
        drawn = {sel: len(els) == 1 and els[0].size["width"] > 0 for sel, els in parts.items()}
        c.check(all(drawn.values()), f"panel {p.get_attribute('data-plane')}: box, both ellipses and e(0) drawn {drawn}")
    shot(d, "02b-guarantee.png")


def without_javascript(c, table_id):
    d = driver(javascript=False)
    try:
        open_page(d, "/design")
        c.check(d.find_element(By.CSS_SELECTOR, "noscript p, main p.problem").is_displayed(),
                "JavaScript is off (the form's noscript note shows)")
        c.check(not d.find_element(By.ID, "submit").is_enabled(), "no JS: the form cannot submit (no token in a URL)")
        open_page(d, "/")
        c.check(len(d.find_elements(By.CSS_SELECTOR, "table.list tbody tr")) >= 2, "no JS: the tables list renders")
        open_page(d, "/tables/" + table_id)
        text = d.find_element(By.TAG_NAME, "main").text
        c.check(len(d.find_elements(By.CSS_SELECTOR, "svg.guarantee g.panel")) == 2,
                "no JS: the guarantee picture is drawn (server-side)")
        for expected in ["Certificate margins", "lemma1_diagonal", "Predictor analysis", "RMS position error",
                         "Compact JWS", "What the proof covers"]:
            c.check(expected in text, f"no JS: the table page shows {expected}")
        c.check(bool(d.execute_script("const i = document.querySelector('img.report'); return i.complete && i.naturalWidth > 0")),
                "no JS: the report image loads")
        shot(d, "06-table-without-javascript.png")
        open_page(d, "/profiles")
        c.check("robot-1" in d.find_element(By.TAG_NAME, "main").text, "no JS: the profiles list renders")
        c.urls += [json.loads(e["message"])["message"]["params"]["request"]["url"]
                   for e in d.get_log("performance")
                   if json.loads(e["message"])["message"].get("method") == "Network.requestWillBeSent"]
    except Exception:
        shot(d, "failure-no-javascript.png")
        raise
    finally:
        d.quit()


def main():
    # scripts/test-browser's timeout sends SIGTERM: unwind, so that the drivers quit (and
    # take their Chromium with them) in the `finally` blocks.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(124))
    started = time.monotonic()
    c = Checks()
    try:
        with_javascript(c)
        _, page = api("GET", "/v1/gain-tables?limit=1")
        without_javascript(c, page["items"][0]["id"])
    except Exception as e:
        traceback.print_exc()
        c.check(False, f"the run completed ({e})")
    own = (BASE + "/", "blob:" + BASE + "/")
    foreign = sorted({u for u in c.urls if not u.startswith(own)})
    c.check(len(c.urls) > 10 and not foreign,
            f"all {len(c.urls)} requests went to {BASE} {foreign if foreign else ''}")
    violations = [m for m in c.console if "Content Security Policy" in m or "Refused to" in m]
    c.check(not violations, f"no CSP violation in the console {violations if violations else ''}")
    errors = [m for m in c.console if "SEVERE" in m or "Uncaught" in m]
    if errors:
        log(f"console messages: {errors}")
    log(f"{'FAILED' if c.failures else 'passed'}: {c.failures} failure(s) in {time.monotonic() - started:.1f} s")
    sys.exit(1 if c.failures else 0)


if __name__ == "__main__":
    main()

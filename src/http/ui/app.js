// The design form of /design: posts the specification to POST /v1/gain-tables (and to
// POST /v1/frontiers for the frontier plot) with the token the engineer entered, kept in this
// tab's sessionStorage only. Builds every node with createElement/textContent (never innerHTML),
// so nothing a server or a user typed can run as markup. Loaded from this origin only (CSP).
"use strict";

(function () {
  const TOKEN_KEY = "pdc-gains-token";
  const TIMEOUT_MS = 180000;

  function $(id) {
    return document.getElementById(id);
  }

  // el("p", {class: "x"}, "text", child, ...)
  function el(tag, attrs, ...children) {
    const node = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (v !== null && v !== undefined) node.setAttribute(k, v);
    }
    for (const c of children) {
      if (c === null || c === undefined) continue;
      node.append(typeof c === "string" ? document.createTextNode(c) : c);
    }
    return node;
  }

  function show(target, ...nodes) {
    target.replaceChildren(...nodes.filter((n) => n));
  }

  function fmt(x) {
    if (x === null || x === undefined) return "none";
    if (typeof x !== "number") return String(x);
    return Number(x.toPrecision(6)).toString();
  }

  function token() {
    return $("token").value.trim();
  }

  function parseSpecification(out) {
    try {
      return JSON.parse($("specification").value);
    } catch (e) {
      show(out, el("p", { class: "problem" }, "The specification is not valid JSON: " + e.message));
      $("specification").focus();
      return null;
    }
  }

  async function postJson(path, body) {
    const headers = { "Content-Type": "application/json", Accept: "application/json" };
    if (token()) headers.Authorization = "Bearer " + token();
    const response = await fetch(path, {
      method: "POST",
      headers,
      body: JSON.stringify(body),
      credentials: "omit",
      signal: AbortSignal.timeout(TIMEOUT_MS),
    });
    let json = null;
    try {
      json = await response.json();
    } catch (_) {
      json = null;
    }
    return { status: response.status, ok: response.ok, json };
  }

  // An RFC 9457 problem: status, title, detail, the field to blame.
  function problemNodes(status, problem) {
    const p = problem || {};
    const nodes = [
      el("p", { class: "problem" }, el("strong", {}, `${status} ${p.title || "Error"}`), ": " + (p.detail || "no detail")),
    ];
    if (typeof p.field === "string") {
      nodes.push(el("p", {}, "Field: ", el("code", {}, p.field === "" ? "(the whole body)" : p.field)));
    }
    if (status === 401) {
      nodes.push(el("p", {}, "Enter a valid write token above."));
    }
    return nodes;
  }

  function applyNearest(key, value) {
    const spec = parseSpecification($("result"));
    if (!spec) return;
    if (key === "sigma_squared") {
      spec.input_limit = spec.input_limit || {};
      spec.input_limit.sigma_squared = value;
    } else {
      spec.decay_rate = value;
    }
    $("specification").value = JSON.stringify(spec, null, 2);
    const label = key === "sigma_squared" ? "σ²" : "decay rate";
    show(
      $("result"),
      el("p", { id: "applied" }, `Applied ${label} = ${fmt(value)} to the specification. Submit it to design the table.`),
    );
    $("submit").focus();
  }

  function infeasibleNodes(problem) {
    const nodes = [el("h3", {}, "Infeasible: no certified gains for this specification")];
    if (problem.refutation && typeof problem.refutation.statement === "string") {
      nodes.push(
        el(
          "p",
          { id: "refutation" },
          "Proven: " + problem.refutation.statement + " (exact; re-check the 422 body with ",
          el("code", {}, "pdc-gains verify FILE"),
          ")",
        ),
      );
    }
    if (Array.isArray(problem.failed) && problem.failed.length) {
      nodes.push(
        el(
          "ul",
          { id: "failed" },
          ...problem.failed.map((f) => el("li", {}, el("code", {}, String(f.condition)), ": " + String(f.reason))),
        ),
      );
    }
    const nearest = problem.nearest_feasible || {};
    const buttons = [];
    for (const [key, label] of [
      ["sigma_squared", "input limit σ²"],
      ["decay_rate", "decay rate"],
    ]) {
      const value = nearest[key];
      if (typeof value === "number") {
        const b = el("button", { type: "button", id: "apply-" + key }, `Apply the nearest feasible ${label} = ${fmt(value)}`);
        b.addEventListener("click", () => applyNearest(key, value));
        buttons.push(el("li", {}, b));
      } else {
        buttons.push(el("li", {}, `No feasible ${label} near this specification.`));
      }
    }
    nodes.push(el("p", {}, "Nearest feasible settings (each with the rest of the specification unchanged):"));
    nodes.push(el("ul", { id: "nearest", class: "buttons" }, ...buttons));
    return nodes;
  }

  async function design(event) {
    event.preventDefault();
    const out = $("result");
    const spec = parseSpecification(out);
    if (!spec) return;
    show(out, el("p", {}, "Synthesizing, certifying and verifying… (seconds)"));
    $("submit").disabled = true;
    try {
      const r = await postJson("/v1/gain-tables", spec);
      if (r.ok && r.json && r.json.id) {
        const id = r.json.id;
        const t = r.json.table || {};
        const cert = t.certificate || {};
        show(
          out,
          el(
            "p",
            { class: "created" },
            r.status === 201 ? "New table " : "This specification's table exists already: ",
            el("a", { href: "/tables/" + encodeURIComponent(id), id: "new-table" }, id),
            ` (HTTP ${r.status}; certificate ${cert.holds ? "holds" : "fails"}; predictor gain ${fmt((t.predictor || {}).gain)}).`,
          ),
        );
      } else if (r.status === 422 && r.json && r.json.nearest_feasible) {
        show(out, ...infeasibleNodes(r.json));
      } else {
        show(out, ...problemNodes(r.status, r.json));
      }
    } catch (e) {
      show(out, el("p", { class: "problem" }, "The request failed: " + e.message));
    } finally {
      $("submit").disabled = false;
    }
  }

  let frontierUrl = null;

  async function frontier() {
    const out = $("frontier-result");
    const spec = parseSpecification(out);
    if (!spec) return;
    show(out, el("p", {}, "Computing the frontier (12 points)…"));
    $("frontier").disabled = true;
    try {
      const r = await postJson("/v1/frontiers", { specification: spec, points: 12 });
      if (r.status === 404 || r.status === 405) {
        show(out, el("p", { id: "frontier-missing" }, "This service has no POST /v1/frontiers (yet)."));
        return;
      }
      if (!r.ok || !r.json) {
        show(out, ...problemNodes(r.status, r.json));
        return;
      }
      const f = r.json;
      let plot = el("p", { id: "frontier-none" }, "No plot: Lemma 1 fails even at decay rate 0 (the polytope cannot be stabilized).");
      if (typeof f.svg === "string") {
        // The SVG as an image (a blob: URL): it never becomes part of this document, and the
        // CSP allows images from blob: only, nothing else.
        if (frontierUrl) URL.revokeObjectURL(frontierUrl);
        frontierUrl = URL.createObjectURL(new Blob([f.svg], { type: "image/svg+xml" }));
        plot = el("img", {
          id: "frontier-plot",
          class: "report",
          src: frontierUrl,
          alt: "Feasibility frontier: the smallest input limit σ² for each decay rate, with the requested point",
        });
      }
      const requested = f.requested || {};
      const rows = (f.points || []).map((p) =>
        el("tr", {}, el("td", { class: "num" }, fmt(p.decay_rate)), el("td", { class: "num" }, fmt(p.smallest_sigma_squared))),
      );
      show(
        out,
        el(
          "p",
          {},
          `Largest certified decay rate ${fmt(f.largest_decay_rate)}${f.decay_rate_unbounded ? " or more (the search stopped at its cap)" : ""}; ` +
            `observer ${fmt(f.observer_largest_decay_rate)}${f.observer_decay_rate_unbounded ? " or more" : ""}; ` +
            `requested decay rate ${fmt(requested.decay_rate)} with σ² = ${fmt(requested.sigma_squared)}.`,
        ),
        plot,
        el(
          "table",
          { class: "data" },
          el("caption", {}, "Frontier points"),
          el("thead", {}, el("tr", {}, el("th", { scope: "col" }, "Decay rate"), el("th", { scope: "col" }, "Smallest σ²"))),
          el("tbody", {}, ...rows),
        ),
      );
    } catch (e) {
      show(out, el("p", { class: "problem" }, "The request failed: " + e.message));
    } finally {
      $("frontier").disabled = false;
    }
  }

  function init() {
    const form = $("design-form");
    if (!form) return;
    const tokenInput = $("token");
    tokenInput.value = sessionStorage.getItem(TOKEN_KEY) || "";
    tokenInput.addEventListener("input", () => {
      if (token()) sessionStorage.setItem(TOKEN_KEY, token());
      else sessionStorage.removeItem(TOKEN_KEY);
    });
    const load = (id) => () => {
      $("specification").value = $(id).textContent.trim();
      $("specification").focus();
    };
    $("load-feasible").addEventListener("click", load("example-feasible"));
    $("load-paper").addEventListener("click", load("example-paper"));
    form.addEventListener("submit", design);
    $("frontier").addEventListener("click", frontier);
    for (const id of ["load-feasible", "load-paper", "submit", "frontier"]) $(id).disabled = false;
  }

  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", init);
  else init();
})();

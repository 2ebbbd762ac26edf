// granflux dashboard: keeps the page live. Every 2 s it reads the JSON the
// page names in data-poll; when that changed (or 10 s passed) it reloads
// the page's live part (data-live, HTML rendered by the server) into
// <main>. No framework, no build step, nothing from outside this origin.
"use strict";
(function () {
  const body = document.body;
  const poll = body.dataset.poll;
  const live = body.dataset.live;
  if (!poll || !live) {
    return;
  }
  let last = null;
  let loaded = Date.now();
  let polls = 0;
  async function fetchOk(url, accept) {
    const r = await fetch(url, { credentials: "same-origin", headers: { accept: accept } });
    if (r.status === 401 || r.redirected) {
      window.location.assign("/login");
      throw new Error("not logged in");
    }
    if (!r.ok) {
      throw new Error(url + ": HTTP " + r.status);
    }
    return r.text();
  }
  async function tick() {
    try {
      const now = await fetchOk(poll, "application/json");
      JSON.parse(now);
      if (last === null) {
        last = now;
      } else if (now !== last || Date.now() - loaded > 10000) {
        const html = await fetchOk(live, "text/html");
        const doc = new DOMParser().parseFromString(html, "text/html");
        document.getElementById("live").replaceChildren(...doc.body.childNodes);
        last = now;
        loaded = Date.now();
        body.dataset.reloads = String(Number(body.dataset.reloads || "0") + 1);
      }
      polls += 1;
      body.dataset.polls = String(polls);
      delete body.dataset.pollError;
    } catch (e) {
      body.dataset.pollError = String(e);
      console.error("granflux dashboard: " + e);
    }
    window.setTimeout(tick, 2000);
  }
  window.setTimeout(tick, 500);
})();

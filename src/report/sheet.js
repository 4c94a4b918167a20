// The human-evaluation sheet (vti humaneval sheet): one instruction at a time, in an order that is
// shuffled for each rater but the same every time that rater opens the sheet, four 1-5 scales,
// and the ratings downloaded as JSON for `vti humaneval summarize`. Nothing is sent anywhere;
// work in progress is kept in the browser's local storage so that a reload loses nothing.
"use strict";
(function () {
  var data = JSON.parse(document.getElementById("sheet-data").textContent);
  var dims = data.dimensions.map(function (d) { return d.key; });
  var byId = {};
  data.items.forEach(function (it) { byId[it.id] = it; });
  var rater = null, order = [], at = 0, ratings = {};

  // FNV-1a over the UTF-8 bytes of a string: the shuffle's seed, from the rater id and the
  // sheet's seed, so that each rater gets their own order and gets it again on reload.
  function fnv1a(text) {
    var bytes = new TextEncoder().encode(text), h = 0x811c9dc5;
    for (var i = 0; i < bytes.length; i++) {
      h ^= bytes[i];
      h = Math.imul(h, 0x01000193) >>> 0;
    }
    return h >>> 0;
  }
  // mulberry32: a small seeded generator; Math.random could not give the same order twice.
  function generator(seed) {
    var a = seed >>> 0;
    return function () {
      a = (a + 0x6d2b79f5) >>> 0;
      var t = a;
      t = Math.imul(t ^ (t >>> 15), t | 1);
      t ^= t + Math.imul(t ^ (t >>> 7), t | 61);
      return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
    };
  }
  function shuffled(ids, seed) {
    var out = ids.slice(), next = generator(seed);
    for (var i = out.length - 1; i > 0; i--) {
      var j = Math.floor(next() * (i + 1));
      var t = out[i]; out[i] = out[j]; out[j] = t;
    }
    return out;
  }

  function storageKey() { return "vti-humaneval:" + data.sheet + ":" + rater; }
  function save() {
    try { localStorage.setItem(storageKey(), JSON.stringify({ at: at, ratings: ratings })); } catch (e) { /* private mode: keep going without */ }
  }
  function load() {
    try {
      var s = JSON.parse(localStorage.getItem(storageKey()) || "null");
      if (s && typeof s === "object") {
        ratings = s.ratings || {};
        at = Math.min(Math.max(0, s.at | 0), order.length - 1);
      }
    } catch (e) { ratings = {}; at = 0; }
  }
  function complete(id) {
    var r = ratings[id];
    return !!r && dims.every(function (d) { return r[d] >= 1 && r[d] <= 5; });
  }
  function ratedCount() { return order.filter(complete).length; }

  function show() {
    var id = order[at], item = byId[id];
    var box = document.getElementById("item");
    box.setAttribute("data-item", id);
    document.getElementById("item-id").textContent = id;
    var frames = document.getElementById("frames");
    frames.textContent = "";
    item.images.forEach(function (src, k) {
      var fig = document.createElement("figure");
      var img = document.createElement("img");
      img.src = src;
      img.alt = "keyframe " + (k + 1);
      var cap = document.createElement("figcaption");
      cap.textContent = (k + 1) + " / " + item.images.length;
      fig.appendChild(img);
      fig.appendChild(cap);
      frames.appendChild(fig);
    });
    document.getElementById("instruction").textContent = item.instruction;
    var mine = ratings[id] || {};
    Array.prototype.forEach.call(document.querySelectorAll(".scale button"), function (b) {
      var on = mine[b.getAttribute("data-dim")] === Number(b.getAttribute("data-score"));
      b.setAttribute("aria-pressed", on ? "true" : "false");
    });
    var done = ratedCount();
    document.getElementById("progress").textContent =
      "Route " + (at + 1) + " of " + order.length + " · " + done + " rated" +
      (complete(id) ? " · this one is rated" : "");
    var bar = document.getElementById("bar");
    bar.max = order.length;
    bar.value = done;
    document.getElementById("prev").disabled = at === 0;
    document.getElementById("next").disabled = at === order.length - 1;
    document.getElementById("finished").classList.toggle("hidden", done !== order.length);
  }

  function start() {
    var name = document.getElementById("rater").value.trim();
    if (!name) {
      document.getElementById("intro-msg").textContent = "Enter your name or rater id first.";
      return;
    }
    rater = name;
    order = shuffled(data.items.map(function (it) { return it.id; }), fnv1a(rater + "\u0000" + data.seed));
    at = 0;
    ratings = {};
    load();
    document.getElementById("who").textContent = rater;
    document.getElementById("intro").classList.add("hidden");
    document.getElementById("rating").classList.remove("hidden");
    show();
  }

  function download() {
    var out = {
      vti_humaneval: 1,
      sheet: data.sheet,
      rater: rater,
      seed: data.seed,
      order: order,
      complete: ratedCount() === order.length,
      ratings: order.filter(complete).map(function (id) {
        var scores = {};
        dims.forEach(function (d) { scores[d] = ratings[id][d]; });
        return { item: id, scores: scores };
      })
    };
    var blob = new Blob([JSON.stringify(out, null, 1) + "\n"], { type: "application/json" });
    var a = document.createElement("a");
    a.href = URL.createObjectURL(blob);
    a.download = "ratings-" + data.sheet + "-" + rater.replace(/[^A-Za-z0-9._-]/g, "_") + ".json";
    document.body.appendChild(a);
    a.click();
    a.remove();
    document.getElementById("saved").textContent = "Downloaded " + out.ratings.length + " rated routes.";
  }

  document.getElementById("start").addEventListener("click", start);
  document.getElementById("rater").addEventListener("keydown", function (e) { if (e.key === "Enter") start(); });
  document.getElementById("prev").addEventListener("click", function () { if (at > 0) { at--; save(); show(); } });
  document.getElementById("next").addEventListener("click", function () { if (at < order.length - 1) { at++; save(); show(); } });
  document.getElementById("download").addEventListener("click", download);
  Array.prototype.forEach.call(document.querySelectorAll(".scale button"), function (b) {
    b.addEventListener("click", function () {
      var id = order[at];
      ratings[id] = ratings[id] || {};
      ratings[id][b.getAttribute("data-dim")] = Number(b.getAttribute("data-score"));
      save();
      show();
    });
  });
})();

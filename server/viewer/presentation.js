// Presentation mode: the scene alone on the screen, the panel hidden, full screen if the
// browser allows. The key P (outside a text box) or the floating button "Show panel" brings
// the panel back; the panel's button "Presentation mode" calls toggle() from the server.
//
// The panel is the positioned box (viser's floating control panel) that holds the marker
// [data-swarmlab-presentation]; it is hidden by an attribute of its own, which React leaves
// alone when it redraws the panel.
(() => {
  if (window.swarmlabPresentation) return; // one set of listeners per page, however often sent
  const KEY = "p";
  const HIDDEN = "data-swarmlab-presenting-hidden";
  const SHOW_ID = "swarmlab-show-panel";

  const style = document.createElement("style");
  style.textContent =
    `[${HIDDEN}] { display: none !important; }` +
    `#${SHOW_ID} { position: fixed; right: 16px; bottom: 16px; z-index: 1000;` +
    ` padding: 8px 14px; border: none; border-radius: 6px; cursor: pointer;` +
    ` font: 600 15px sans-serif; color: #fff; background: rgba(34, 139, 230, 0.55); }` +
    `#${SHOW_ID}:hover { background: rgba(34, 139, 230, 0.95); }`;
  document.head.appendChild(style);

  // The floating panel: the nearest positioned ancestor of the marker.
  function panel() {
    let element = document.querySelector("[data-swarmlab-presentation]");
    while (element && element !== document.body) {
      const position = getComputedStyle(element).position;
      if (position === "absolute" || position === "fixed") return element;
      element = element.parentElement;
    }
    return null;
  }

  function showButton(shown) {
    let button = document.getElementById(SHOW_ID);
    if (!shown) {
      if (button) button.remove();
      return;
    }
    if (button) return;
    button = document.createElement("button");
    button.id = SHOW_ID;
    button.textContent = "Show panel (P)";
    button.addEventListener("click", () => toggle());
    document.body.appendChild(button);
  }

  function toggle() {
    const box = panel();
    if (!box) return;
    const presenting = !box.hasAttribute(HIDDEN);
    if (presenting) {
      box.setAttribute(HIDDEN, "");
      if (document.fullscreenEnabled && !document.fullscreenElement) {
        document.documentElement.requestFullscreen().catch(() => {}); // needs a recent gesture
      }
    } else {
      box.removeAttribute(HIDDEN);
      if (document.fullscreenElement) document.exitFullscreen().catch(() => {});
    }
    showButton(presenting);
    window.dispatchEvent(new Event("resize"));
  }

  function typing(target) {
    return (
      target instanceof HTMLInputElement ||
      target instanceof HTMLTextAreaElement ||
      target instanceof HTMLSelectElement ||
      (target instanceof HTMLElement && target.isContentEditable)
    );
  }

  document.addEventListener("keydown", (event) => {
    if (event.key.toLowerCase() !== KEY || event.ctrlKey || event.metaKey || event.altKey) return;
    if (event.repeat || typing(event.target)) return;
    event.preventDefault();
    toggle();
  });
  window.swarmlabPresentation = { toggle };
})();

// Typed numbers apply once, when confirmed: Enter, or leaving the box. Escape drops them.
//
// viser's number boxes (a number input, a slider's box) send their value at every keystroke.
// For the boxes an element [data-typed-boxes] lists (viser uuids), this script holds the
// keystrokes: the box shows what is typed and nothing is sent. On Enter or when the box loses
// focus, the typed text, as it stands, goes to the server through the hidden text input
// [data-typed-channel] names, as JSON {"box": uuid, "text": "...", "n": count}; the box shows
// the value in force again until the server answers with the value it applied. A slider
// dragged, or a box's arrows, still change the value at once: they send no keystrokes.
(() => {
  if (window.swarmlabTypedEntry) return; // one set of listeners per page, however often sent
  window.swarmlabTypedEntry = true;
  const typing = new Map(); // box being typed in -> {uuid, channel}
  let sent = 0;

  // The control whose box `input` is, if a marker lists it: a number input carries its uuid,
  // a slider's box sits beside the slider that carries it.
  function heldBox(input) {
    if (!(input instanceof HTMLInputElement)) return null;
    const row = input.closest(".mantine-Flex-root");
    const slider = row && row.querySelector(":scope > .mantine-Slider-root");
    const ids = [input.id, slider && slider.id].filter(Boolean);
    for (const marker of document.querySelectorAll("[data-typed-boxes]")) {
      const listed = marker.dataset.typedBoxes.split(" ");
      const uuid = ids.find((id) => listed.includes(id));
      if (uuid) return { uuid, channel: marker.dataset.typedChannel };
    }
    return null;
  }

  // Hand `message` to the server: write it into the channel's input as React expects.
  function send(channel, message) {
    const label = document.querySelector(`label[for="${channel}"]`);
    const input = label && label.closest(".mantine-Flex-root").querySelector("input");
    if (!input) return;
    const setValue = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, "value").set;
    setValue.call(input, JSON.stringify({ ...message, n: ++sent }));
    input.dispatchEvent(new Event("input", { bubbles: true }));
  }

  function finish(box, confirm) {
    const held = typing.get(box);
    if (!held) return;
    typing.delete(box);
    const text = box.value;
    box.value = box.defaultValue; // the value in force, as the page last drew it
    if (confirm) send(held.channel, { box: held.uuid, text });
  }

  // Keep a held box's typing from the page's own handlers (which would send it).
  function hold(event) {
    const held = heldBox(event.target);
    if (!held) return;
    event.stopImmediatePropagation();
    if (event.type === "input") typing.set(event.target, held);
  }

  document.addEventListener("input", hold, true);
  document.addEventListener("change", hold, true);
  document.addEventListener(
    "keydown",
    (event) => {
      if (!typing.has(event.target) || !["Enter", "Escape"].includes(event.key)) return;
      event.preventDefault();
      event.stopImmediatePropagation();
      finish(event.target, event.key === "Enter");
    },
    true,
  );
  document.addEventListener("focusout", (event) => finish(event.target, true), true);
})();

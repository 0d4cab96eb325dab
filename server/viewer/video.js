// A short video of the live scene: the browser records its own WebGL canvas (MediaRecorder on
// the canvas's stream, WebM) for the given seconds and downloads it. A red badge shows while it
// records; it is not in the canvas, so not in the video.
(() => {
  if (window.swarmlabVideo) return; // one recorder per page, however often sent
  let recording = false;

  function badge(text) {
    let element = document.getElementById("swarmlab-recording");
    if (text === null) {
      if (element) element.remove();
      return;
    }
    if (!element) {
      element = document.createElement("div");
      element.id = "swarmlab-recording";
      element.style.cssText =
        "position:fixed;left:16px;bottom:16px;z-index:1000;padding:6px 12px;" +
        "border-radius:6px;font:600 15px sans-serif;color:#fff;background:rgba(220,38,38,0.85)";
      document.body.appendChild(element);
    }
    element.textContent = text;
  }

  function download(blob, filename) {
    const link = document.createElement("a");
    link.href = URL.createObjectURL(blob);
    link.download = filename;
    document.body.appendChild(link);
    link.click();
    link.remove();
    setTimeout(() => URL.revokeObjectURL(link.href), 60_000);
  }

  function record(seconds, filename) {
    const canvas = document.querySelector("canvas[data-engine]");
    if (recording || !canvas || !window.MediaRecorder) return;
    const type = ["video/webm;codecs=vp9", "video/webm;codecs=vp8", "video/webm"].find((t) =>
      MediaRecorder.isTypeSupported(t),
    );
    if (!type) return;
    recording = true;
    const recorder = new MediaRecorder(canvas.captureStream(30), {
      mimeType: type,
      videoBitsPerSecond: 8_000_000,
    });
    const chunks = [];
    recorder.ondataavailable = (event) => event.data.size && chunks.push(event.data);
    recorder.onstop = () => {
      recording = false;
      badge(null);
      download(new Blob(chunks, { type: "video/webm" }), filename);
    };
    recorder.start(1000);
    const end = Date.now() + seconds * 1000;
    const tick = () => {
      const left = Math.ceil((end - Date.now()) / 1000);
      if (left <= 0) return recorder.stop();
      badge(`● Recording the scene: ${left} s`);
      setTimeout(tick, 250);
    };
    tick();
  }

  window.swarmlabVideo = { record };
})();

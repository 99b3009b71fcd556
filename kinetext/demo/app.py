"""The web demo: a Gradio page around `generation.Generator`, `io.export` and `render.html`.

A sentence, a length and a seed go in; an mp4 stick figure, the interactive 3D view (in a sandboxed iframe)
and downloads (BVH, npy, json) come out. Gradio draws the page and runs the queue; this module only checks the
inputs, bounds the work, and keeps every request's files in its own folder under one demo folder.

- Inputs: the sentence follows `kinetext.text.words.validate_sentence` (invisible control/format characters
  dropped, whitespace collapsed, at least one letter) with at most `max_chars` characters; the length is 0
  (predicted from the sentence, capped at `max_seconds`) or up to `max_seconds`; the seed is a whole number in
  0..2**31-1 (recorded; no effect on the deterministic paper models).
- Takes: with a generative checkpoint (the token family, `generation.masked.MaskedGenerator`) a request makes
  `takes` takes of the sentence, seeds seed .. seed + takes - 1, in one batch: the 3D view shows them side by side
  on one clock (`render.html`), the video is the first take, and each take has its downloads
  (`kinetext-seedN.{bvh,npy,json}`). The paper model is deterministic: one take, `kinetext.*`.
- Errors in the input or in generation are shown in the page (`gr.Error`); unexpected ones are logged on the
  server and the page says only that generation failed, never a traceback.
- Concurrency: Gradio's queue runs `concurrency` requests at a time and holds up to `max_queue` waiting; the
  model call itself is serialised by a lock (it sets torch's global seed), rendering runs in parallel.
- Files: `<workdir>/requests/<random id>/kinetext.{mp4,bvh,npy,json,html}`; names are fixed here, never taken
  from the request, and checked to resolve inside the request folder. Only the newest `keep_requests` folders
  are kept. Gradio copies what it serves into `<workdir>/gradio-cache` (GRADIO_TEMP_DIR), pruned hourly.
- Request size: an ASGI middleware (`BodyLimit`, hand-written: Starlette has no body-size limit) answers 413 to
  any HTTP body over `max_body_bytes`. Uploads are off (`NoUploads`: the page has no file input).
- Memory: Gradio keeps every session's last outputs (the 3D view page: tens of kB) for the newest `max_sessions`
  sessions only, and after each request `release_memory` collects its figures and trims the heap, so a server's
  memory stays bounded however many requests it serves (tests/test_demo_memory.py).
"""

from __future__ import annotations

import html
import logging
import os
import shutil
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kinetext.render.stick import StickConfig

log = logging.getLogger(__name__)

EXAMPLES = (  # what the bundled model does well (kinetext/assets/MODEL_CARD.md, "What it does")
    "a person walks forward, then waves with the right hand",
    "an exhausted person walks forward",
    "a person turns around",
    "a person walks backwards",
    "someone jumps up and down in place",
    "a person raises the left hand, then waves with both hands",
)
MAX_SEED = 2**31 - 1
DOWNLOADS = (".bvh", ".npy", ".json")
BASENAME = "kinetext"


class DemoInputError(ValueError):
    """A request the demo refuses (its message is shown in the page)."""


@dataclass(frozen=True)
class DemoConfig:
    checkpoint: Path | None = None  # None: the bundled checkpoint
    workdir: Path | None = None  # the demo folder; None: a new temporary folder
    max_chars: int = 300
    max_seconds: float = 12.0
    default_seconds: float = 4.0
    concurrency: int = 2
    max_queue: int = 64
    keep_requests: int = 64
    max_sessions: int = 16  # Gradio keeps each browser session's last outputs in memory
    trust_checkpoint: bool = False  # see kinetext.models.bundle.load_bundle
    max_body_bytes: int = 64 * 1024  # any HTTP request body (the page sends a few hundred bytes)
    takes: int = 4  # takes per request of a generative checkpoint (seeds seed..seed+takes-1); the paper model: 1
    device: str = "cpu"
    # small and low-dpi: a 4 s clip (50 frames at 12.5 Hz) renders in about a second
    stick: StickConfig = field(default_factory=lambda: StickConfig(width_in=4.8, height_in=3.6, dpi=72))

    def validate(self) -> DemoConfig:
        if self.max_chars < 1:
            raise ValueError(f"demo: max_chars must be at least 1, got {self.max_chars}")
        if not 0 < self.max_seconds <= 120:
            raise ValueError(f"demo: max_seconds must be in (0, 120], got {self.max_seconds}")
        if not 0 <= self.default_seconds <= self.max_seconds:
            raise ValueError(f"demo: default_seconds must be in [0, {self.max_seconds}], got {self.default_seconds}")
        if min(self.concurrency, self.max_queue, self.keep_requests, self.max_sessions) < 1:
            raise ValueError("demo: concurrency, max_queue, keep_requests and max_sessions must be >= 1")
        if self.max_body_bytes < 1024:
            raise ValueError(f"demo: max_body_bytes must be >= 1024, got {self.max_body_bytes}")
        from kinetext.render.html import MAX_TAKES

        if not 1 <= self.takes <= MAX_TAKES:
            raise ValueError(f"demo: takes must be in 1..{MAX_TAKES}, got {self.takes}")
        return self


@dataclass
class DemoResult:
    video: Path
    view_html: str  # the self-contained viewer page (render.html)
    files: list[Path]  # the downloads: .bvh, .npy, .json (of each take)
    status: str
    folder: Path
    seeds: list[int] = field(default_factory=list)  # the takes' seeds, in the view's order


def clean_sentence(text: object, max_chars: int) -> str:
    """The sentence to generate from (`text.words.validate_sentence`, the rule every entry point shares, with the
    demo's shorter limit), or DemoInputError saying what is wrong with it."""
    from kinetext.text.words import EmptySentenceError, SentenceError, validate_sentence

    if text is None or (isinstance(text, str) and not text.strip()):
        raise DemoInputError("type a sentence")
    try:
        return validate_sentence(text, max_chars)
    except EmptySentenceError as e:
        raise DemoInputError(f"type a sentence with words ({e})") from None
    except SentenceError as e:
        raise DemoInputError(str(e)) from None


def clean_seconds(value: object, max_seconds: float) -> float:
    try:
        s = float(value) if value is not None else 0.0
    except (TypeError, ValueError):
        raise DemoInputError(f"length must be a number of seconds, got {value!r}") from None
    if not np.isfinite(s) or not 0 <= s <= max_seconds:
        raise DemoInputError(f"length must be between 0 (automatic) and {max_seconds:g} seconds, got {s:.12g}")
    return s


def clean_seed(value: object) -> int:
    try:
        f = float(value) if value is not None else 0.0
    except (TypeError, ValueError):
        raise DemoInputError(f"seed must be a whole number, got {value!r}") from None
    if not np.isfinite(f) or f != int(f) or not 0 <= f <= MAX_SEED:
        raise DemoInputError(f"seed must be a whole number in 0..{MAX_SEED}, got {value!r}")
    return int(f)


REQUEST_MARK = ".kinetext-demo-request"  # in every request folder the demo makes; a folder without it is not pruned


class DemoBackend:
    """What a request runs: checked inputs -> a motion -> files in a fresh request folder."""

    def __init__(self, config: DemoConfig = DemoConfig(), generator=None):
        self.config = config.validate()
        if generator is None:
            from kinetext.generation.generate import Generator

            generator = Generator.load(config.checkpoint, device=config.device, trust=config.trust_checkpoint)
        self.generator = generator
        root = Path(config.workdir) if config.workdir else Path(tempfile.mkdtemp(prefix="kinetext-demo-"))
        self.workdir = root.resolve()
        self.requests = self.workdir / "requests"
        self.requests.mkdir(parents=True, exist_ok=True)
        self._model_lock = threading.Lock()
        self._prune_lock = threading.Lock()

    # ---- files ---------------------------------------------------------------------------------------------
    def new_folder(self) -> Path:
        self._prune()
        folder = self.requests / uuid.uuid4().hex
        folder.mkdir()
        (folder / REQUEST_MARK).touch()  # whose it is: pruning removes only folders with this mark
        return folder

    @staticmethod
    def file_in(folder: Path, name: str) -> Path:
        """`folder/name`, refusing any name that would resolve outside `folder`."""
        p = (folder / name).resolve()
        if p.parent != folder.resolve():
            raise DemoInputError(f"{name!r}: not a file name inside the request folder")
        return p

    def _prune(self) -> None:
        with self._prune_lock:
            ours = (
                p for p in self.requests.iterdir() if p.is_dir() and not p.is_symlink() and (p / REQUEST_MARK).is_file()
            )
            folders = sorted(ours, key=lambda p: p.stat().st_mtime)
            for old in folders[: max(0, len(folders) - self.config.keep_requests + 1)]:
                shutil.rmtree(old, ignore_errors=True)

    # ---- one request ---------------------------------------------------------------------------------------
    @property
    def takes(self) -> int:
        """Takes per request: `config.takes` for a generative checkpoint (one with `generate_takes`), else 1."""
        return self.config.takes if hasattr(self.generator, "generate_takes") else 1

    def _generate(self, sentence: str, seconds: float, seed: int) -> list:
        gen = self.generator
        k = self.takes

        def make(**length):
            if k == 1:
                return [gen.generate(sentence, seed=seed, **length)]
            return gen.generate_takes(sentence, k, seed=seed, **length)

        with self._model_lock:
            if seconds > 0:
                return make(seconds=seconds)
            if self._predicted_frames(sentence) > self.config.max_seconds * gen.fps:  # cap first, not after
                return make(seconds=self.config.max_seconds)
            takes = make()  # the checkpoint's length model
            if max(g.frames for g in takes) > self.config.max_seconds * gen.fps:  # the estimate read the words as
                takes = make(seconds=self.config.max_seconds)  # written: rare
            return takes

    def _predicted_frames(self, sentence: str) -> int:
        """The default length the generator would choose (its clause plan and length model), before generating:
        a request for "automatic" never generates more than max_seconds."""
        try:
            return self.generator.planned_frames(sentence)
        except (ValueError, AttributeError):  # no usable length model: the generation itself says so
            return 0

    def run(self, sentence: object, seconds: object = None, seed: object = 0) -> DemoResult:
        try:
            return self._run(sentence, seconds, seed)
        finally:
            release_memory()

    def _run(self, sentence: object, seconds: object, seed: object) -> DemoResult:
        from kinetext.render.export import ExportOptions, write_outputs
        from kinetext.render.html import Take, write_takes_html

        text = clean_sentence(sentence, self.config.max_chars)
        secs = clean_seconds(self.config.default_seconds if seconds is None else seconds, self.config.max_seconds)
        seed_ = clean_seed(seed)
        if seed_ + self.takes - 1 > MAX_SEED:
            raise DemoInputError(f"seed must be at most {MAX_SEED - self.takes + 1} ({self.takes} takes from it)")
        t0 = time.perf_counter()
        takes = self._generate(text, secs, seed_)
        t1 = time.perf_counter()
        folder = self.new_folder()
        files: list[Path] = []
        for k, g in enumerate(takes):
            stem = BASENAME if len(takes) == 1 else f"{BASENAME}-seed{g.seed}"
            exts = ((".mp4", ".html") if len(takes) == 1 else (".mp4",) if k == 0 else ()) + DOWNLOADS
            opts = ExportOptions(
                sentence=text, model_id=g.model_id, stick=self.config.stick,
                extra={"seed": g.seed, "segments": g.segments, **({"rewrites": g.rewrites} if g.rewrites else {})},
            )  # fmt: skip
            files += write_outputs([self.file_in(folder, stem + ext) for ext in exts], g.positions, g.fps, opts)
        if len(takes) > 1:  # one view, the takes side by side on one clock
            view = [Take(g.positions, g.fps, f"seed {g.seed}") for g in takes]
            files.insert(1, write_takes_html(self.file_in(folder, BASENAME + ".html"), view, text))
        t2 = time.perf_counter()
        video, page = files[0], files[1]
        g = takes[0]
        seeds = [t.seed for t in takes]
        which = f"seed {seed_}" if len(takes) == 1 else f"{len(takes)} takes, seeds {seeds[0]}..{seeds[-1]}"
        status = (
            f"{g.frames} frames ({g.frames / g.fps:.1f} s at {g.fps:g} fps), {which}, "
            f"{len(g.segments)} segment(s); generated in {t1 - t0:.2f} s, rendered in {t2 - t1:.2f} s"
            + (f"; read {g.rewrites_text()} (words the model never saw)" if g.rewrites else "")
        )
        return DemoResult(video, page.read_text(encoding="utf-8"), files[2:], status, folder, seeds)


_release_lock = threading.Lock()


def release_memory() -> None:
    """After a request: collect the reference cycles it left (matplotlib figures) and hand freed
    heap pages back to the system (glibc `malloc_trim`; threads get their own malloc arenas, which otherwise keep
    what a request used). Without this the server's RSS grew request after request (tests/test_demo_memory.py)."""
    import ctypes
    import ctypes.util
    import gc

    with _release_lock:
        gc.collect()
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
            libc.malloc_trim(0)
        except (OSError, AttributeError):  # not glibc (macOS, musl): the collection alone
            pass


def view_iframe(page: str, height: int = 520) -> str:
    """The viewer page inside a sandboxed iframe (scripts only: no access to the demo page)."""
    return (
        f'<iframe id="kinetext-view" title="interactive 3D view" sandbox="allow-scripts" scrolling="no" '
        f'style="width:100%;height:{height}px;border:0" srcdoc="{html.escape(page, quote=True)}"></iframe>'
    )


def build_app(backend: DemoBackend):
    """The Gradio Blocks page for `backend` (queue configured; call `.launch` or use `launch`)."""
    os.environ["GRADIO_TEMP_DIR"] = str(backend.workdir / "gradio-cache")  # read when components are built
    os.environ.setdefault("GRADIO_ANALYTICS_ENABLED", "False")
    import gradio as gr

    cfg = backend.config

    def respond(sentence, seconds, seed):
        try:
            r = backend.run(sentence, seconds, seed)
        except (ValueError, FileNotFoundError) as e:  # input, length or encoder errors: one line, in the page
            raise gr.Error(str(e).splitlines()[0] if str(e) else type(e).__name__, print_exception=False) from None
        except Exception:
            log.exception("demo: generation failed")
            raise gr.Error("generation failed (an internal error; see the server log)", print_exception=False) from None
        return str(r.video), view_iframe(r.view_html), [str(p) for p in r.files], r.status

    with gr.Blocks(title="kinetext demo", analytics_enabled=False, delete_cache=(600, 3600)) as demo:
        gr.Markdown(
            "# kinetext: sentences to 3D human motion\n"
            "Type an English sentence describing an action (e.g. *walk*, *wave*, *raise a hand*, and a style); "
            "join actions with *then* or *while*. Length 0 lets the model choose it."
            + (
                f" This model is generative: each request shows {backend.takes} takes (seeds *seed* .. "
                f"*seed* + {backend.takes - 1}) side by side in the 3D view; the video is the first."
                if backend.takes > 1
                else ""
            )
        )
        with gr.Row():
            with gr.Column(scale=1):
                sentence = gr.Textbox(
                    label="sentence",
                    lines=2,
                    max_length=cfg.max_chars,
                    value=EXAMPLES[0],
                    placeholder="a person walks forward, then waves",
                    elem_id="sentence",
                )
                gr.Examples(examples=[[e] for e in EXAMPLES], inputs=[sentence], label="examples")
                seconds = gr.Slider(
                    0, cfg.max_seconds, value=cfg.default_seconds, step=0.5, label="length (s, 0 = automatic)",
                    elem_id="seconds",
                )  # fmt: skip
                seed = gr.Number(value=0, precision=0, minimum=0, maximum=MAX_SEED, label="seed", elem_id="seed")
                button = gr.Button("Generate", variant="primary", elem_id="generate")
                status = gr.Textbox(label="status", interactive=False, elem_id="status")
                files = gr.File(
                    label="downloads (BVH, npy, json)" + (" of each take" if backend.takes > 1 else ""),
                    file_count="multiple", interactive=False, elem_id="downloads",
                )  # fmt: skip
            with gr.Column(scale=2):
                video = gr.Video(
                    label="animation", autoplay=True, loop=True, interactive=False, height=400, elem_id="video"
                )
                view = gr.HTML(label="interactive 3D view", elem_id="view", js_on_load=None)
        for component in (sentence, seconds, seed):
            # the raw value reaches clean_sentence / clean_seconds / clean_seed, which refuse it with a message
            # (Gradio's own conversion fails on "abc" or a JSON list with an empty error and a server traceback)
            component.preprocess = _raw_value
        button.click(respond, [sentence, seconds, seed], [video, view, files, status], api_name="generate")
        sentence.submit(respond, [sentence, seconds, seed], [video, view, files, status], api_name=False)
    demo.queue(max_size=cfg.max_queue, default_concurrency_limit=cfg.concurrency)
    demo.validate_inputs = _validate_inputs  # a request with missing values: one message, no traceback
    return demo


def _raw_value(payload):
    return payload


def _validate_inputs(block_fn, inputs: list) -> None:
    import gradio as gr

    if len(inputs) < len(block_fn.inputs):
        raise gr.Error(
            f"the request has {len(inputs)} of the {len(block_fn.inputs)} inputs (sentence, length, seed)",
            print_exception=False,
        )


class NoUploads:
    """ASGI middleware: the page has no file inputs, so Gradio's upload routes (`POST .../upload`, which stores
    any file for an hour) answer 404."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if (
            scope["type"] == "http"
            and scope.get("method") == "POST"
            and scope.get("path", "").rstrip("/").endswith("/upload")
        ):
            body = b"uploads are not accepted"
            headers = [(b"content-type", b"text/plain"), (b"content-length", str(len(body)).encode())]
            await send({"type": "http.response.start", "status": 404, "headers": headers})
            await send({"type": "http.response.body", "body": body})
            return None
        return await self.app(scope, receive, send)


class BodyLimit:
    """ASGI middleware: refuse request bodies over `max_bytes` with 413 (by Content-Length, and while streaming)."""

    def __init__(self, app, max_bytes: int):
        self.app, self.max_bytes = app, max_bytes

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        length = dict(scope.get("headers") or []).get(b"content-length")
        if length is not None and (not length.isdigit() or int(length) > self.max_bytes):
            return await _refuse(send, self.max_bytes)
        seen = 0

        async def limited():
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_bytes:
                    raise _TooLarge
            return message

        try:
            return await self.app(scope, limited, send)
        except _TooLarge:
            return await _refuse(send, self.max_bytes)


class _TooLarge(Exception):
    pass


async def _refuse(send, max_bytes: int) -> None:
    body = f"request body over {max_bytes} bytes".encode()
    headers = [(b"content-type", b"text/plain"), (b"content-length", str(len(body)).encode())]
    await send({"type": "http.response.start", "status": 413, "headers": headers})
    await send({"type": "http.response.body", "body": body})


def serve(backend: DemoBackend, host: str = "127.0.0.1", port: int | None = 7860, block: bool = True):
    """Build the page for `backend` and serve it on host:port (port None: a free one from 7860). Returns
    (demo, url); with block=True only after the server stops (Ctrl-C)."""
    from starlette.middleware import Middleware

    demo = build_app(backend)
    _, url, _ = demo.launch(
        server_name=host,
        server_port=port,
        share=False,
        show_error=False,
        allowed_paths=[str(backend.requests)],
        prevent_thread_lock=not block,
        footer_links=[],
        quiet=not block,
        ssr_mode=False,
        mcp_server=False,
        pwa=False,
        inbrowser=False,
        state_session_capacity=backend.config.max_sessions,
        max_file_size=1024,  # nothing is uploaded (NoUploads refuses the route); a bound all the same
        app_kwargs={
            "middleware": [Middleware(NoUploads), Middleware(BodyLimit, max_bytes=backend.config.max_body_bytes)]
        },
    )
    return demo, url


def launch(config: DemoConfig, host: str = "127.0.0.1", port: int | None = 7860, block: bool = True):
    """Load the model, build the page and serve it (see `serve`)."""
    return serve(DemoBackend(config), host, port, block)

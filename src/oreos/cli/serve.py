"""``oreos serve``: localization as an HTTP service (model and map loaded once)."""

from __future__ import annotations

import os
import signal
from pathlib import Path
from types import FrameType

import typer

from oreos.cli.common import err_console, handle_errors, on_interrupt
from oreos.cli.options import K, Index, MapWeights, QuerySensor, float_option, int_option
from oreos.service.config import MAX_WORKERS


def register(app: typer.Typer) -> None:
    @app.command("serve")
    @handle_errors
    def serve_cmd(
        map_dir: Path = typer.Argument(..., help="Map folder made by `oreos build-map`."),
        host: str = typer.Option("127.0.0.1", "--host", help="Address to listen on; anything but loopback needs --token."),
        port: int = int_option(8765, "--port", "-p", lo=0, hi=65535, help="TCP port (0: any free port; the URL "
                               "printed names it)."),
        workers: int = int_option(2, "--workers", "-j", lo=1, hi=MAX_WORKERS, help="Workers running the localizer: "
                                  "processes by default, threads with --threads (the network at 1 thread each, "
                                  "ONNX Runtime or torch)."),
        queue: int = int_option(8, "--queue", lo=0, hi=100_000, help="Requests that may wait for a worker; more get "
                                "503 + Retry-After."),
        timeout_s: float = float_option(10.0, "--timeout-s", lo=0.0, lo_open=True, hi=86_400.0, unit="s",
                                        help="Deadline of a request, queue wait included (504 after it)."),
        token: str = typer.Option(None, "--token", envvar="OREOS_SERVE_TOKEN",
                                  help="Require 'Authorization: Bearer TOKEN' (16+ characters): the token guards "
                                  "POST /localize, GET /map and GET /openapi.json; /docs and /redoc are off (a "
                                  "browser cannot send it); /health stays open."),
        k: K = 5,
        max_mb: float = float_option(64.0, "--max-mb", lo=0.0, lo_open=True, hi=4096.0, unit="MiB",
                                     help="Largest scan accepted, in MiB (413 above)."),
        weights: MapWeights = None,
        index: Index = "auto",
        cache_mb: float = float_option(None, "--cache-mb", lo=0.0, hi=1_048_576.0, unit="MB",
                                       help="Prepared map places each worker keeps for ICP, in MB (default: the "
                                       "localizer's, LocalizerConfig.cache_mb; about 1.8 MB a place of an HDL-64E "
                                       "map): a place not in it is prepared on its way, 5-10 ms CPU."),
        preload: int = int_option(0, "--preload", lo=0, hi=10_000_000, help="Map places prepared at start (within "
                                  "--cache-mb)."),
        processes: bool = typer.Option(True, "--processes/--threads",
                                       help="One child process a worker (own localizer and place cache; the "
                                            "default: the localizer holds the GIL, so threads add no throughput), or "
                                            "--threads: worker threads in one process (less memory, quicker start)."),
        sensor: QuerySensor = None,
    ) -> None:
        """Serve POST /localize (a scan's bytes with an X-Filename header, or a multipart upload; answers the
        JSON line of `oreos localize --json`; ?k=N overrides --k), GET /health (200 once loaded) and GET /map.

        At most WORKERS + QUEUE requests are admitted at once; more get 503 with
        Retry-After. A payload that is no scan gets 400 with the reader's one-line
        message. SIGTERM or Ctrl-C stops within about 1.5 s (requests still
        waiting get 503). Exit status: 0 after SIGTERM, 1 if the map cannot be
        loaded or the port cannot be had, 130 after Ctrl-C.
        """
        from oreos.map.place_map import PlaceMap
        from oreos.service.extra import require_extra

        require_extra("fastapi", "uvicorn", "multipart")
        from oreos.service.config import ServiceConfig
        from oreos.service.engine import LocalizationService
        from oreos.service.errors import ServiceError
        from oreos.service.server import bind, serve, url_of

        config = ServiceConfig(map_dir=map_dir, host=host, port=port, workers=workers, queue=queue,
                               timeout_s=timeout_s, token=token, k=k, max_mb=max_mb, weights=weights, index=index,
                               processes=processes, cache_mb=cache_mb, preload=preload, sensor=sensor)
        PlaceMap.read_manifest(map_dir)  # a wrong folder fails here, before the port is taken
        if sensor is not None:
            from oreos.sensors.lookup import get_sensor

            get_sensor(sensor)  # an unknown preset or a bad sensor file: one error line, before the port is taken
        sock = bind(host, port)
        url = url_of(sock)
        on_interrupt(f"stopped serving {url}; nothing to keep")
        terminated: list[int] = []

        def on_term(sig: int, frame: FrameType | None) -> None:  # uvicorn re-raises SIGTERM after its shutdown
            terminated.append(sig)

        previous = signal.signal(signal.SIGTERM, on_term)
        service = LocalizationService(config)
        kind = "processes" if processes else "threads"
        err_console.print(f"serving {map_dir} on {url} (pid {os.getpid()}; {workers} worker {kind}, queue {queue}; "
                          f"loading the model and the map, GET {url}/health says when ready)",
                          highlight=False, soft_wrap=True)
        try:
            serve(service, sock, stop_requested=lambda: bool(terminated))
        finally:
            signal.signal(signal.SIGTERM, previous)
            sock.close()
        if service.state == "failed":
            raise ServiceError(service.error if service.error.startswith(str(map_dir)) else f"{map_dir}: {service.error}")
        st = service.stats()
        done = f"{st.completed} localizations, {st.rejected} refused as busy" if st is not None else "nothing served"
        err_console.print(f"stopped{' (SIGTERM)' if terminated else ''}: {done}", highlight=False, soft_wrap=True)

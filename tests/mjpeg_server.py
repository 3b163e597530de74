"""A camera on 127.0.0.1 for the live-source tests: MJPEG over HTTP (multipart/x-mixed-replace), the
stream IP cameras and ESP32 boards serve, which cv2.VideoCapture reads through FFmpeg.

Each connection sends its share of one global frame sequence and then closes, as a camera dropping
off the Wi-Fi does; frame i shows the colour finder's person box shifted by ``shift(i)`` px, so every
per-frame record says which frame it was made from."""

import contextlib
import http.server
import socket
import threading
import time

import cv2

from export_helpers import frame_with_objects

H, W = 96, 128
COW = (80, 40, 120, 90)


def shift(i):
    return 3 * (i % 12)


def person_box(i):
    return (4 + shift(i), 10, 34 + shift(i), 60)


def frame(i):
    """Frame i of the sequence: a red person box moving right 3 px a frame (wrapping after 12), a fixed cow."""
    return frame_with_objects(H, W, person_box(i), COW)


class MjpegCamera:
    """``plan[k]`` frames on the k-th connection (the last entry for all later ones; None: endless),
    ``interval`` s apart. ``url`` is the stream; ``connections`` counts the GETs served."""

    def __init__(self, plan, interval=0.0):
        self.plan, self.interval = list(plan), interval
        self.sent, self.connections, self.stop = 0, 0, threading.Event()
        self.lock = threading.Lock()
        camera = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):
                if self.path != "/stream":
                    self.send_error(404)
                    return
                with camera.lock:
                    count = camera.plan[min(camera.connections, len(camera.plan) - 1)]
                    camera.connections += 1
                self.send_response(200)
                self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
                self.end_headers()
                with contextlib.suppress(BrokenPipeError, ConnectionResetError):
                    camera.serve(self.wfile, count)

            def log_message(self, *args):
                pass

        self.server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/stream"
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)

    def serve(self, wfile, count):
        n = 0
        while (count is None or n < count) and not self.stop.is_set():
            with self.lock:
                i, self.sent = self.sent, self.sent + 1
            jpeg = cv2.imencode(".jpg", frame(i), [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()
            wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n" % len(jpeg))
            wfile.write(jpeg + b"\r\n")
            wfile.flush()
            n += 1
            if self.interval:
                time.sleep(self.interval)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        """Stop serving and free the port: later connections are refused, as a camera that is gone."""
        if not self.stop.is_set():
            self.stop.set()
            self.server.shutdown()
            self.server.server_close()


def closed_port_url(path="/stream"):
    """An http URL on 127.0.0.1 where nothing listens (a port just bound and released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return f"http://127.0.0.1:{port}{path}"

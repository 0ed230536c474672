"""`hsi-render view --serve PORT`: the site over HTTP (Python's own server), for a remote machine
(ssh -L PORT:localhost:PORT). It stops on Ctrl-C or SIGTERM: the CLI's handlers only flag the
signal, so the main thread watches for it while a thread serves."""
import functools
import http.server
import threading
from pathlib import Path

from scenes.errors import InputError
from scenes.io_utils import check_stop, readable_inside
from scenes.output_names import SITE_INDEX


MAX_CONNECTIONS = 32      # open at once: past this a new one is closed at once (idle ones once took every thread)
IDLE_TIMEOUT_S = 10       # a connection that sends nothing for this long is closed


class _SiteHandler(http.server.SimpleHTTPRequestHandler):
    """Serves only regular files that resolve inside the site, with no directory listings: a
    downloaded site may ship links (`leak.txt -> /etc/passwd`, `root -> /`)."""
    timeout = IDLE_TIMEOUT_S

    def log_message(self, format, *args):  # noqa: A002  (the stdlib's name)
        pass

    def send_head(self):
        """A path the file system cannot name (a NUL byte: `%00`) is a 400, not a traceback on
        the server's stderr; a link, a folder without its index.html, or anything outside the
        site is a 404."""
        try:
            path = Path(self.translate_path(self.path))
        except ValueError:
            path = None
        if path is None or "\0" in str(path):
            self.send_error(400, "bad path")
            return None
        root = Path(self.directory)
        if path.is_dir() and not path.is_symlink():
            path = path / SITE_INDEX
        try:
            ok = path.is_file() and readable_inside(root, path) is not None
        except (InputError, OSError, ValueError):
            ok = False
        if not ok:
            self.send_error(404, "not found")
            return None
        try:
            return super().send_head()
        except ValueError:
            self.send_error(400, "bad path")
            return None

    def list_directory(self, path):  # never a listing
        self.send_error(404, "not found")
        return None


class _BoundedServer(http.server.ThreadingHTTPServer):
    daemon_threads = True

    def __init__(self, *args, **kwargs):
        self._slots = threading.BoundedSemaphore(MAX_CONNECTIONS)
        super().__init__(*args, **kwargs)

    def process_request(self, request, client_address):
        if not self._slots.acquire(blocking=False):  # full: close this one, keep serving the others
            self.shutdown_request(request)
            return
        super().process_request(request, client_address)

    def process_request_thread(self, request, client_address):
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._slots.release()

    def handle_error(self, request, client_address):  # a client gone or timed out: no traceback
        pass


def bind(site_dir, port, host="127.0.0.1"):
    """The server, bound (before the site is built, so a port in use is said at once); InputError
    naming the port when it cannot be had."""
    handler = functools.partial(_SiteHandler, directory=str(site_dir))
    try:
        return _BoundedServer((host, int(port)), handler)
    except OSError as exc:
        raise InputError(f"cannot listen on {host}:{port} ({exc.strerror or exc})", field="--serve") from None


def serve(server, site_dir):
    """Serve until Ctrl-C or SIGTERM."""
    host, port = server.server_address[:2]
    with server:
        print(f"serving {site_dir} at http://{host}:{port}/ (Ctrl-C stops)", flush=True)
        thread = threading.Thread(target=server.serve_forever, name="hsi-view-server", daemon=True)
        thread.start()
        try:
            while thread.is_alive():
                thread.join(0.2)
                check_stop()
        finally:
            server.shutdown()

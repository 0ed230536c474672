"""`hsi-render view --serve PORT`: the site over HTTP (Python's own server), for a remote machine
(ssh -L PORT:localhost:PORT). It stops on Ctrl-C or SIGTERM: the CLI's handlers only flag the
signal, so the main thread watches for it while a thread serves."""
import functools
import http.server
import threading

from scenes.errors import InputError
from scenes.io_utils import check_stop


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format, *args):  # noqa: A002  (the stdlib's name)
        pass

    def send_head(self):
        """A path the file system cannot name (a NUL byte: `%00`) is a 400, not a traceback on
        the server's stderr."""
        try:
            return super().send_head()
        except ValueError:
            self.send_error(400, "bad path")
            return None


def bind(site_dir, port, host="127.0.0.1"):
    """The server, bound (before the site is built, so a port in use is said at once); InputError
    naming the port when it cannot be had."""
    handler = functools.partial(_QuietHandler, directory=str(site_dir))
    try:
        return http.server.ThreadingHTTPServer((host, int(port)), handler)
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

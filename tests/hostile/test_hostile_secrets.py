"""Issue 18, secrets: no password of a source reaches stdout, stderr, a record or a file name.

``redact`` is checked on a table of credential shapes and by a property test over a broad alphabet;
then ``gnv2 predict`` on sources that never open (a closed port on 127.0.0.1) must say so in exactly
one line, and the secret's bytes must be nowhere: stdout, stderr (FFmpeg's own lines included: they
are kept off it) and every file under ``--out``. The cases that depend on a fresh process (FFmpeg
reads its log level once per process; ``--verbose``; credentials from the environment or a file) run
``gnv2`` as a child (harness.run_gnv2); the rest of the table runs in-process with file descriptor 2
captured (capfd), so FFmpeg's direct writes are caught there too.
"""

import base64
import json
import os
from contextlib import contextmanager
from pathlib import Path
from urllib.parse import unquote

import cv2
import pytest
from export_helpers import colour_finder_onnx
from harness import Result, assert_one_error, run_gnv2
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from mjpeg_server import MjpegCamera

from gnv2.runtime.credentials import credentials_from, split_credentials
from gnv2.runtime.detector import Detector
from gnv2.runtime.sources import has_backend
from gnv2.utils.errors import UserError
from gnv2.utils.redact import encode_userinfo, redact, split_url, strip_credentials, with_credentials

CLOSED = "127.0.0.1:9"  # the discard port: nothing listens there, so a connection is refused at once
NOT_UTF8 = os.fsdecode(b"\xff")  # what Python makes of a byte of argv that is not UTF-8
needs_ffmpeg = pytest.mark.skipif(not has_backend(cv2.CAP_FFMPEG), reason="no FFmpeg videoio backend (http://)")
SEEDED = settings(derandomize=True, database=None, deadline=None, max_examples=200)

REDACTED = [  # text as given (url=True: one --source) -> as every message prints it
    ("rtsp://admin:pa/ss@host/live", True, "rtsp://***@host/live"),
    ("rtsp://u:p@ss@host:554/x", True, "rtsp://***@host:554/x"),
    ("rtsp://u:a:b:c@host/x", True, "rtsp://***@host/x"),
    ("rtsp://u:p%40ss@127.0.0.1:9/live", True, "rtsp://***@127.0.0.1:9/live"),
    ("rtmp://u:s3?cr#et@host/app", True, "rtmp://***@host/app"),
    ("rtsp://u:pa ss@host/x", True, "rtsp://***@host/x"),  # a space, in a whole --source
    ("http://cam/v.cgi?user=a&password=S", True, "http://cam/v.cgi?user=***&password=***"),
    ("https://cam/x?token=abc;sig=def#frag", True, "https://cam/x?token=***;sig=***#***"),
    ("http://cam/x?SECRETKEY", True, "http://cam/x?***"),
    ("http://cam/x?next=a@b", True, "http://***@b"),  # an '@' in the query: masked too much, never too little
    ("rtsp://admin@host/", True, "rtsp://***@host/"),
    ("rtsp://host/live", True, "rtsp://host/live"),
    ("--source rtsp://u:pw@h/x: could not open", False, "--source rtsp://***@h/x: could not open"),
    ("[tcp @ 0x55] Connection to tcp://127.0.0.1:9?timeout=0 failed", False,
     "[tcp @ 0x55] Connection to tcp://127.0.0.1:9?timeout=*** failed"),
    ("rtspsrc location=rtsp://u:p@h/ ! decodebin ! appsink", False,
     "rtspsrc location=rtsp://***@h/ ! decodebin ! appsink"),
    ("rtspsrc location=rtsp://h/ user-id=admin user-pw=hunter2 ! appsink", False,
     "rtspsrc location=rtsp://h/ user-id=*** user-pw=*** ! appsink"),
    ("two: rtsp://a:x@h1/ and http://b:y@h2/?k=v", False, "two: rtsp://***@h1/ and http://***@h2/?k=***"),
]


@pytest.mark.parametrize("text, url, shown", REDACTED, ids=[r[0][:40] for r in REDACTED])
def test_redact_masks_each_credential_shape(text, url, shown):
    assert redact(text, url=url) == shown
    assert redact(shown, url=url) == shown  # masking twice changes nothing


@pytest.mark.parametrize("url, stem", [("rtsp://admin:pa/ss@h:554/live?ch=1", "rtsp://h:554/live"),
                                       ("http://u:p@ss@h/v.cgi?password=S#x", "http://h/v.cgi"),
                                       ("rtmp://h/app", "rtmp://h/app")])
def test_file_names_keep_no_userinfo_query_or_fragment(url, stem):
    assert strip_credentials(url) == stem


@pytest.mark.parametrize("url, sent", [("rtsp://admin:pa/ss@h/live", "rtsp://admin:pa%2Fss@h/live"),
                                       ("rtsp://u:p%40ss@h/x", "rtsp://u:p%40ss@h/x"),
                                       ("rtsp://u:p@ss:w?#@h:5/x?a=1", "rtsp://u:p%40ss%3Aw%3F%23@h:5/x?a=1"),
                                       ("rtsp://h/x", "rtsp://h/x")])
def test_a_typed_password_reaches_ffmpeg_percent_encoded(url, sent):
    """FFmpeg ends the authority at the first '/', '?' or '#': a password holding one must be encoded."""
    assert encode_userinfo(url) == sent


BROAD = st.characters(blacklist_categories=("Cs",), blacklist_characters="\r\n\x00")  # '/ @ : ? # %' and spaces in
SCHEMES = st.sampled_from(["rtsp", "rtsps", "rtmp", "http", "https"])


@SEEDED
@given(scheme=SCHEMES, user=st.text(BROAD, min_size=1, max_size=16), tail=st.text(BROAD, max_size=24))
def test_any_userinfo_is_masked_whole(scheme, user, tail):
    password = "Zq" + tail  # 'Zq' is in no masked text, so `not in` can fail only by a leak
    url = f"{scheme}://{user}:{password}@cam.example:554/live"
    assert redact(url, url=True) == f"{scheme}://***@cam.example:554/live"
    assert password not in redact(url, url=True)
    assume(not any(c.isspace() for c in user + password))  # in free text a URL ends at whitespace
    line = f"--source {url}: could not open the stream"
    assert redact(line) == f"--source {scheme}://***@cam.example:554/live: could not open the stream"
    assert password not in redact(line)


@SEEDED
@given(user=st.text(BROAD, min_size=1, max_size=16).filter(lambda u: ":" not in u),
       password=st.text(BROAD, max_size=24))
def test_credentials_are_inserted_encoded_and_never_shown(user, password):
    opened = with_credentials("rtsp://cam.example/live?ch=1", user, password)
    head, userinfo, rest = split_url(opened)
    assert (head, rest) == ("rtsp://", "cam.example/live?ch=1") and not set(userinfo) & set("/?#@ ")
    name, _, secret = userinfo.partition(":")
    assert (unquote(name), unquote(secret)) == (user, password)  # what the camera gets is what was typed
    assert redact(opened, url=True) == "rtsp://***@cam.example/live?ch=***"


QUERY_TEXT = st.text(st.characters(blacklist_categories=("Cs", "Zs", "Cc"), blacklist_characters="&;#@"), min_size=1,
                     max_size=20).filter(lambda t: not any(c.isspace() for c in t))


@SEEDED
@given(user=QUERY_TEXT, token=QUERY_TEXT)
def test_any_query_value_is_masked(user, token):
    masked = "http://cam/v.cgi?user=***&password=***"
    assert redact(f"http://cam/v.cgi?user={user}&password={token}", url=True) == masked
    assert redact(f"rtmp://cam/app?token={token} failed") == "rtmp://cam/app?token=*** failed"


@pytest.mark.parametrize("value, message", [("nocolon", "no ':' in it"), (":pw", "the user is empty"),
                                            (("u", "p\nq"), "not one line"), (42, "expected one line")])
def test_malformed_credentials_are_refused_without_quoting_them(value, message):
    with pytest.raises(UserError, match=message) as e:
        split_credentials(value, "--credentials-env CAM")
    assert "pw" not in str(e.value) and "nocolon" not in str(e.value)


def test_credentials_come_from_one_named_place(tmp_path):
    assert credentials_from("CAM", environ={"CAM": "u:p:w@x"}) == ("u", "p:w@x")
    assert credentials_from(None, None) is None
    with pytest.raises(UserError, match="CAM: that environment variable is not set"):
        credentials_from("CAM", environ={})
    with pytest.raises(UserError, match="give one of them"):
        credentials_from("CAM", tmp_path / "f")


@pytest.fixture(autouse=True)
def unset_videoio_levels(monkeypatch):
    """No OpenCV/FFmpeg level from outside (a child inherits this environment), and none left behind
    (``gnv2 predict`` in-process sets them for its process)."""
    for name in ("OPENCV_FFMPEG_LOGLEVEL", "OPENCV_LOG_LEVEL"):
        monkeypatch.setenv(name, "")
        monkeypatch.delenv(name)


@pytest.fixture(scope="module")
def finder(tmp_path_factory):
    return colour_finder_onnx(tmp_path_factory.mktemp("finder") / "finder.onnx", imgsz=64)


def assert_secret_nowhere(result, out, *secrets):
    """No secret in stdout, stderr, or the bytes (or name) of any file under ``out``."""
    files = [p for p in Path(out).rglob("*") if p.is_file()] if Path(out).exists() else []
    for secret in secrets:
        assert secret not in result.out and secret not in result.err, (secret, result.err)
        for path in files:
            assert secret.encode() not in path.read_bytes() and secret not in str(path), (secret, path)


def predict_in_process(capfd, *argv):
    """``gnv2 predict ARGV`` in this process, with stdout and stderr caught at the file descriptors."""
    from gnv2.cli import main

    capfd.readouterr()
    code = main(["predict", *map(str, argv)])
    caught = capfd.readouterr()
    return Result(code, caught.out, caught.err)


SOURCES = {  # id -> (--source, the secrets that must appear nowhere, exit code, words of the error line)
    "percent-encoded-at": (f"rtsp://user:p%40ss@{CLOSED}/live", ["p%40ss", "p@ss"], 2, f"rtsp://***@{CLOSED}/live"),
    "slash-in-password": (f"rtsp://admin:pa/ss@{CLOSED}/live", ["pa/ss", "pa%2Fss"], 2, f"rtsp://***@{CLOSED}/live"),
    "at-and-colon": (f"rtsp://admin:p@ss:w0rd@{CLOSED}/live", ["p@ss:w0rd", "ss:w0rd", "w0rd"], 2, "rtsp://***@"),
    "query-and-hash": (f"rtmp://bob:Qs3c?r#t@{CLOSED}/app", ["Qs3c", "r#t"], 2, f"rtmp://***@{CLOSED}/app"),
    "http-query-password": (f"http://{CLOSED}/v.cgi?user=camadmin&password=Hq7zS3cret", ["Hq7zS3cret", "camadmin"], 2,
                            "?user=***&password=***"),
    "https-token": (f"https://{CLOSED}/live?token=T0kenXYZ", ["T0kenXYZ"], 2, "?token=***"),
    "http-userinfo": (f"http://robot:hunter2@{CLOSED}/stream", ["hunter2"], 2, f"http://***@{CLOSED}/stream"),
    "gstreamer-location": ("rtspsrc location=rtsp://u:Gs3cretP@h/ ! decodebin ! appsink", ["Gs3cretP"], 3,
                           "location=rtsp://***@h/"),
    "gstreamer-user-pw": ("rtspsrc location=rtsp://h/ user-id=u user-pw=Gpw5ecret ! appsink", ["Gpw5ecret"], 3,
                          "user-pw=***"),
    "unsupported-scheme": ("ftp://me:Ftp5ecret@127.0.0.1/x", ["Ftp5ecret"], 2, "ftp://***@127.0.0.1/x"),
    "not-utf8": (f"rtsp://me:Nu8secret@h{NOT_UTF8}/x", ["Nu8secret"], 2, "not valid UTF-8"),
}


@pytest.mark.parametrize("case", list(SOURCES))
def test_a_source_that_fails_prints_no_secret(finder, tmp_path, capfd, case):
    source, secrets, rc, words = SOURCES[case]
    out = tmp_path / "out"
    result = predict_in_process(capfd, "--weights", finder, "--source", source, "--out", out, "--reconnect", "0")
    assert_one_error(result, "predict", words, rc=rc)
    assert_secret_nowhere(result, out, *secrets)


def test_the_issues_rtsp_example_in_a_fresh_process_is_one_line(finder, tmp_path):
    """Nothing listens on port 9: FFmpeg's own 'Connection refused' line stays off stderr."""
    out = tmp_path / "out"
    result = run_gnv2("predict", "--weights", finder, "--source", f"rtsp://user:p%40ss@{CLOSED}/live", "--out", out,
                      "--reconnect", "0", cwd=tmp_path)
    assert_one_error(result, "predict", f"--source rtsp://***@{CLOSED}/live: could not open the stream")
    assert "tcp @" not in result.err and not out.exists()
    assert_secret_nowhere(result, out, "p%40ss", "p@ss", "user:")


def test_verbose_keeps_ffmpegs_lines_redacted_in_a_log(finder, tmp_path):
    out = tmp_path / "out"
    source = f"http://{CLOSED}/v.cgi?user=camadmin&password=Hq7zS3cret"
    result = run_gnv2("predict", "--weights", finder, "--source", source, "--out", out, "--reconnect", "0",
                      "--verbose", "--credentials-env", "CAM", env={"CAM": "robot:Env5ecret/@"}, cwd=tmp_path)
    assert_one_error(result, "predict", "?user=***&password=***: could not open the stream")
    log = (out / "videoio.log").read_text()
    assert "Connection refused" in log and "tcp @" in log  # FFmpeg's own line: caught, not on stderr
    assert_secret_nowhere(result, out, "Hq7zS3cret", "camadmin", "Env5ecret", "robot")


@pytest.mark.parametrize("mode, words", [(0o600, [f"--source rtsp://{CLOSED}/live: could not open the stream"]),
                                         (0o644, ["--credentials-file", "readable by every user", "chmod 600"])])
def test_credentials_from_a_file_stay_out_of_every_output(finder, tmp_path, capfd, mode, words):
    creds, out = tmp_path / "cam.creds", tmp_path / "out"
    creds.write_text("admin:F1le/Secr@t\n")
    creds.chmod(mode)
    result = predict_in_process(capfd, "--weights", finder, "--source", f"rtsp://{CLOSED}/live", "--out", out,
                                "--reconnect", "0", "--credentials-file", creds)
    assert_one_error(result, "predict", *words)
    assert_secret_nowhere(result, out, "F1le", "Secr@t", "admin")


@pytest.mark.parametrize("argv, words", [
    (["--source", "rtsp://u:pw@h/live", "--credentials-env", "CAM"], "holds a user:password already"),
    (["--source", "0", "--credentials-env", "CAM"], "credentials apply only to a stream URL"),
    (["--source", "rtsp://h/live", "--credentials-env", "UNSET_VAR_X"], "UNSET_VAR_X: that environment variable"),
    (["--source", "rtsp://h/live", "--credentials-env", "CAM", "--credentials-file", "f"], "give one of them"),
])
def test_credential_flags_misused_are_one_line(finder, tmp_path, capfd, monkeypatch, argv, words):
    monkeypatch.setenv("CAM", "admin:Cl1Secret")
    result = predict_in_process(capfd, "--weights", finder, "--out", tmp_path / "out", *argv)
    assert_one_error(result, "predict", words)
    assert_secret_nowhere(result, tmp_path / "out", "Cl1Secret")


USER, PASSWORD, TOKEN = "robot", "P@ss/w:rd?#", "Tk3nQ9"


@contextmanager
def camera_behind_basic_auth():
    """The MJPEG test camera, answering only requests that carry USER:PASSWORD (HTTP Basic, as FFmpeg
    sends it after a 401); the query string is ignored. ``seen``: the Authorization headers it got."""
    seen, expected = [], "Basic " + base64.b64encode(f"{USER}:{PASSWORD}".encode()).decode()
    with MjpegCamera([None]) as camera:
        plain = camera.server.RequestHandlerClass

        class Guarded(plain):
            def do_GET(self):
                seen.append(self.headers.get("Authorization"))
                if seen[-1] != expected:
                    self.send_response(401)
                    self.send_header("WWW-Authenticate", 'Basic realm="cam"')
                    self.send_header("Content-Length", "0")
                    self.end_headers()
                    return
                self.path = self.path.split("?")[0]
                plain.do_GET(self)

        camera.server.RequestHandlerClass = Guarded
        yield camera, seen, expected


@needs_ffmpeg
@pytest.mark.parametrize("how", ["typed-in-the-url", "credentials-env"])
def test_a_stream_behind_a_password_runs_and_writes_no_secret(finder, tmp_path, capfd, monkeypatch, how):
    """The password (with '@ / : ? #') reaches the camera as typed, and no output shows it or the token."""
    out = tmp_path / "out"
    with camera_behind_basic_auth() as (camera, seen, expected):
        if how == "typed-in-the-url":
            url, extra = camera.url.replace("http://", f"http://{USER}:{PASSWORD}@") + f"?token={TOKEN}", []
        else:
            monkeypatch.setenv("CAM", f"{USER}:{PASSWORD}")
            url, extra = f"{camera.url}?token={TOKEN}", ["--credentials-env", "CAM"]
        result = predict_in_process(capfd, "--weights", finder, "--source", url, "--out", out, "--max-frames", "3",
                                    *extra)
    assert result.rc == 0 and result.err_lines == [], result.err
    assert expected in seen  # the camera got exactly USER:PASSWORD
    port = camera.url.split(":")[2].split("/")[0]
    stem = f"http_127.0.0.1_{port}_stream"
    assert sorted(p.name for p in out.iterdir()) == [f"{stem}.jsonl", f"{stem}.mp4"]
    records = [json.loads(line) for line in (out / f"{stem}.jsonl").read_text().splitlines()]
    assert [r["image"] for r in records] == [f"{stem}#{i}" for i in range(3)]
    assert_secret_nowhere(result, out, PASSWORD, "P@ss", "w:rd", USER, TOKEN)


@needs_ffmpeg
def test_detector_stream_takes_credentials_apart_from_the_url(finder):
    with camera_behind_basic_auth() as (camera, seen, expected):
        results = list(Detector(finder).stream(camera.url, max_frames=2, timeout=5.0, credentials=(USER, PASSWORD)))
    assert [r.index for r in results] == [0, 1] and expected in seen

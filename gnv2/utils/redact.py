"""One redaction for every message, record and output name that may hold a source's credentials.

Passwords are what people type, not what RFC 3986 allows: ``rtsp://admin:pa/ss@cam/live`` and
``rtsp://u:p@ss@cam`` are both seen. So a URL's userinfo runs to its *last* ``@`` (a password may hold
``/ @ : ? #``), and every query or fragment value is masked too (``?user=***&password=***``), since
cameras take tokens there. GStreamer-style properties that name a secret (``user-pw=...``) are masked
as well. Masking more than needed costs a less telling message; masking less leaks a password.
"""

import re
from urllib.parse import quote, unquote

MASK = "***"
URL = re.compile(r"[A-Za-z][A-Za-z0-9+.-]*://\S*")
SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")
SECRET_PROPERTY = re.compile(r"(?i)\b((?:user-?pw|user-?id|pass(?:wd|word)?|pwd|token|secret|api-?key|auth)=)(\S+)")
QUERY_SEPARATORS = re.compile(r"([&;#])")


def mask_query(query):
    """``a=1&b&c=2#f`` -> ``a=***&***&c=***#***``: each value masked, a bare item (maybe a token) too."""
    items = QUERY_SEPARATORS.split(query)
    for i in range(0, len(items), 2):  # even indices are items, odd ones the separators kept
        key, eq, value = items[i].partition("=")
        items[i] = f"{key}={MASK}" if eq and value else (items[i] if eq or not items[i] else MASK)
    return "".join(items)


def split_url(url):
    """``(scheme://, userinfo or None, the rest)``: the userinfo runs to the *last* ``@``."""
    scheme = SCHEME.match(url)
    head, rest = (scheme.group(0), url[scheme.end():]) if scheme else ("", url)
    userinfo, at, host = rest.rpartition("@")
    return (head, userinfo, host) if at else (head, None, rest)


def redact_url(url):
    """One URL with its userinfo (to the last ``@``) and its query and fragment values masked."""
    head, userinfo, rest = split_url(url)
    cut = min((i for i in (rest.find("?"), rest.find("#")) if i >= 0), default=-1)
    if cut >= 0:
        rest = rest[:cut + 1] + mask_query(rest[cut + 1:])
    return head + ("" if userinfo is None else f"{MASK}@") + rest


def redact(text, url=False):
    """``text`` with every URL's credentials and query values masked (see the module docstring).

    In free text a URL runs to the next whitespace; ``url=True`` says ``text`` is one URL as given (a
    ``--source``), so a password with a space in it is masked to its end as well.
    """
    text = str(text)
    if url and SCHEME.match(text.strip()):
        return redact_url(text.strip())
    return SECRET_PROPERTY.sub(rf"\1{MASK}", URL.sub(lambda m: redact_url(m.group(0)), text))


def strip_credentials(url):
    """A URL without its userinfo, query and fragment: what a file name may show of it."""
    head, _, rest = split_url(url)
    return head + re.split(r"[?#]", rest, maxsplit=1)[0]


def with_credentials(url, user, password):
    """``url`` with ``user:password`` as its userinfo, each percent-encoded (so ``@ / : ? #`` in a
    password reach the camera as typed, not as a host or a path); only for opening, never printing."""
    head, _, rest = split_url(url)
    return f"{head}{quote(user, safe='')}:{quote(password, safe='')}@{rest}"


def encode_userinfo(url):
    """``url`` with the userinfo it was typed with (``admin:pa/ss``) percent-encoded the way FFmpeg
    parses it (``admin:pa%2Fss``); ``%XX`` already there stays as it is."""
    head, userinfo, rest = split_url(url)
    if userinfo is None:
        return url
    user, colon, password = userinfo.partition(":")
    encoded = quote(unquote(user), safe="") + (colon and ":" + quote(unquote(password), safe=""))
    return f"{head}{encoded}@{rest}"

"""The page a student without a credential gets on the viewer's port: a box for the join code.

The gate (``server.viewer.gate``) serves it instead of a plain-text refusal to a browser that
asks for the viewer's page with no credential, with a wrong join code, or after too many wrong
ones. The form sends the code as ``/?join=CODE``, which the gate trades for a cookie as for a
link the presenter shows. The page is self-contained (its style inline, no script, nothing
fetched from elsewhere) and large enough to read and type on a phone.
"""

from __future__ import annotations

import html

PROMPT = "Type the code your teacher shows"
WRONG_CODE = "That code is not right. Look at the code your teacher shows and try again."
NO_CODE = "This viewer admits its presenter only. Ask your teacher for the link."


def too_many(seconds: int) -> str:
    """The message after too many wrong codes from one address, to wait ``seconds`` [s]."""
    return f"Too many wrong codes from this computer. Wait {seconds} seconds, then try again."


_STYLE = """
body { font-family: Arial, "Liberation Sans", sans-serif; background: #f4f6f8; color: #1b1f24;
       margin: 0; display: flex; min-height: 100vh; align-items: center; justify-content: center; }
main { background: #fff; padding: 2.5rem 3rem; border-radius: 12px; text-align: center;
       box-shadow: 0 2px 12px rgba(0, 0, 0, 0.12); max-width: 32rem; }
h1 { font-size: 2rem; margin: 0 0 0.5rem; }
label { display: block; font-size: 1.4rem; margin: 1rem 0; }
input { font-size: 2.2rem; letter-spacing: 0.3em; text-transform: uppercase; text-align: center;
        width: 10em; padding: 0.3em; border: 2px solid #8a939c; border-radius: 8px; }
button { font-size: 1.5rem; margin-top: 1.2rem; padding: 0.5em 2em; border: 0; border-radius: 8px;
         background: #1c6dd0; color: #fff; cursor: pointer; }
.message { font-size: 1.2rem; color: #a3160f; background: #fdecea; padding: 0.7em;
           border-radius: 8px; margin: 1rem 0 0; }
"""


def join_page(message: str = "", *, form: bool = True) -> bytes:
    """The page as UTF-8 HTML: the prompt, ``message`` (if any) above the code box, and the
    box with its button (``form`` False: the message alone, for a viewer without codes)."""
    notice = f'<p class="message" role="alert">{html.escape(message)}</p>' if message else ""
    box = (
        '<form method="get" action="/">'
        f'<label for="join">{html.escape(PROMPT)}</label>'
        '<input id="join" name="join" autocomplete="off" autocapitalize="characters" '
        'spellcheck="false" required autofocus>'
        '<br><button type="submit">Join</button>'
        "</form>"
        if form
        else ""
    )
    page = (
        '<!doctype html><html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>SwarmLab: join the class</title><style>{_STYLE}</style></head>"
        f"<body><main><h1>SwarmLab</h1>{notice}{box}</main></body></html>"
    )
    return page.encode()

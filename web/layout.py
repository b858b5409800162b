"""How the panel is laid out beyond what viser's GUI calls say: one ``<style>`` element per browser.

viser 1.1 lays its control panel out itself (a scrolling column in a movable, minimisable window) and offers no
"does not scroll" slot for a widget. ``page_css`` pins the head of the panel with CSS instead, keyed on the
element ids viser gives its widgets (a button's DOM id is its GUI uuid) and on the status strip's own id:
- STOP and Reset side by side, the status strip under them, ``position: sticky`` at the top of the panel's
  scroll area, so they stay in view at every scroll position while everything below scrolls (the one
  ``overflow: hidden`` wrapper between them and the scroll area becomes ``overflow: clip``, which clips the
  same but lets them stick);
- an input scrolled into view (keyboard focus) lands below the pinned head (``scroll-padding-top``);
- the control panel's minimise control and header drag are switched off (a minimised panel hides STOP);
- the sliders lose viser's companion number box (for stiffness it shows log10 K, the "K [N/m]" entry beside
  each slider shows K itself; and viser 1.1 leaves it enabled on a disabled slider): their marks say the value;
- the strip's own look: the state word's colours, the stale overlay and the age counter (``web.strip``).

tests/test_browser_page_layout.py measures the result with bounding boxes: a viser change that breaks it fails
there.
"""

from __future__ import annotations

from typing import Any

#: The status strip's DOM id (``web.strip`` writes the element, the CSS pins it).
STRIP_ID = "wp-strip"
#: Height of the STOP / Reset row [px]; the strip sticks right under it.
HEAD_ROW_PX = 46
#: The browser shows the stale overlay when no new strip arrived for this long [s] (the strip is resent at
#: least every ``web.status_pass.STATUS_PERIOD_S``).
STALE_AFTER_S = 0.5

#: An input brought into view (by the keyboard, or a test's click) lands below this much of the panel's top, clear
#: of the pinned head (whose height varies with the faults and banners it shows).
SCROLL_PADDING = "max(220px, 40%)"

STATE_COLORS = {"FAULT": "#c92a2a", "STOPPED": "#d9480f", "ENABLED": "#2b8a3e", "disabled": "#495057"}


def dom_id(handle: Any) -> str:
    """The DOM id of a viser GUI widget: its uuid (viser 1.1 renders buttons and sliders with ``id=uuid``)."""
    return str(handle._impl.uuid)


def _head_css(stop: str, reset: str) -> str:
    root = f'div:has(> div > button[id="{stop}"])'
    cell = f"position: sticky; top: 0; z-index: 30; height: {HEAD_ROW_PX}px; box-sizing: border-box;"
    cell += " margin: 0 !important; padding: 8px 8px 6px; background: var(--mantine-color-body);"
    return f"""
.mantine-ScrollArea-viewport div[style*="overflow: hidden"]:has(button[id="{stop}"]) {{ overflow: clip !important; }}
.mantine-ScrollArea-viewport:has(button[id="{stop}"]) {{ scroll-padding-top: {SCROLL_PADDING}; }}
{root} {{ display: grid; grid-template-columns: 3fr 2fr; }}
{root} > * {{ grid-column: 1 / -1; min-width: 0; }}
{root} > div:has(> button[id="{stop}"]) {{ {cell} grid-column: 1; grid-row: 1; padding-right: 4px; }}
{root} > div:has(> button[id="{reset}"]) {{ {cell} grid-column: 2; grid-row: 1; padding-left: 4px; }}
{root} > div:has(#{STRIP_ID}) {{ grid-row: 2; position: sticky; top: {HEAD_ROW_PX}px; z-index: 30;
  background: var(--mantine-color-body); }}
button[id="{stop}"] {{ height: 32px; font-size: 1.05em; font-weight: 700; }}
button[id="{reset}"] {{ height: 32px; }}
[data-dock-minimize] {{ display: none !important; }}
[data-testid="floating-panel-handle"] {{ pointer-events: none; }}
"""


_STRIP_CSS = f"""
@property --wp-s {{ syntax: "<integer>"; inherits: false; initial-value: 0; }}
@property --wp-ds {{ syntax: "<integer>"; inherits: false; initial-value: 0; }}
@keyframes wp-s {{ to {{ --wp-s: 3600; }} }}
@keyframes wp-ds {{ to {{ --wp-ds: 10; }} }}
@keyframes wp-show {{ to {{ visibility: visible; }} }}
#{STRIP_ID} {{ position: relative; padding: 4px 10px 6px; font-size: 0.86em; line-height: 1.45;
  border-bottom: 1px solid var(--mantine-color-gray-4); }}
#{STRIP_ID} .wp-state {{ font-weight: 800; font-size: 1.15em; padding: 0 6px; border-radius: 3px; color: #fff; }}
#{STRIP_ID} .wp-line {{ white-space: normal; }}
#{STRIP_ID} .wp-fault {{ color: {STATE_COLORS["FAULT"]}; font-weight: 600; }}
#{STRIP_ID} .wp-warn {{ background: #fff3bf; border-left: 4px solid #f08c00; padding: 2px 6px; margin: 2px 0; }}
#{STRIP_ID} .wp-alarm {{ background: #ffe3e3; border-left: 4px solid #c92a2a; padding: 2px 6px; margin: 2px 0; }}
#{STRIP_ID} .wp-rec {{ color: #c92a2a; font-weight: 800; }}
#{STRIP_ID} .wp-dim {{ color: var(--mantine-color-dimmed); font-size: 0.92em; }}
#{STRIP_ID} .wp-age::after {{ counter-reset: wps var(--wp-s) wpds var(--wp-ds);
  content: counter(wps) "." counter(wpds) " s";
  animation: wp-s 3600s steps(3600, end) forwards, wp-ds 1s steps(10, end) infinite; }}
#{STRIP_ID} .wp-stale {{ visibility: hidden; animation: wp-show 0s linear {STALE_AFTER_S}s forwards;
  position: absolute; inset: 0; z-index: 5; padding: 6px 10px; background: rgba(255, 224, 102, 0.94);
  color: #5c3c00; font-weight: 700; border: 3px solid #e67700; }}
"""


def _hide_boxes(slider_ids: list[str]) -> str:
    return "".join(f'[id="{i}"] ~ * {{ display: none !important; }}\n' for i in slider_ids)


def hidden_number_boxes_css(slider_ids: list[str]) -> str:
    """A ``<style>`` element hiding the companion number box of these sliders: viser 1.1 leaves that box enabled
    when the slider is disabled (a viewer could type into it), and its marks say what the slider's value is."""
    return f"<style>{_hide_boxes(slider_ids)}</style>"


def masked_css(text_id: str) -> str:
    """A ``<style>`` element that shows the text typed into the viser text input ``text_id`` (its GUI uuid: viser
    1.1 gives it to the input's ``<label for>``, not to the input) as dots, like a password field."""
    row = f'div.mantine-Flex-root:has(> div label[for="{text_id}"])'
    return f"<style>{row} input {{ -webkit-text-security: disc; text-security: disc; }}</style>"


def page_css(stop: str, reset: str, hidden_number_boxes: list[str]) -> str:
    """The ``<style>`` element of one browser's panel: ``stop`` and ``reset`` are the DOM ids of the STOP and
    Reset buttons (``dom_id``); ``hidden_number_boxes`` the sliders whose companion number box is hidden."""
    return f"<style>{_head_css(stop, reset)}{_STRIP_CSS}{_hide_boxes(hidden_number_boxes)}</style>"

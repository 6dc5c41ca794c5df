"""Open an HTML page in headless Chromium (Debian's /usr/bin/chromium through Playwright) at
1280 x 800, check it as the suite's browser test does (no horizontal scroll, every image
loaded, no console error) and write a full-page screenshot.

    python screenshot.py report.html report.png
"""

from __future__ import annotations

import sys
from pathlib import Path

from playwright.sync_api import sync_playwright

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip


def main(page_file: str, png: str) -> int:
    errors: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(Path(page_file).resolve().as_uri())
            widths = page.evaluate("Array.from(document.images).map(i => i.naturalWidth)")
            scroll = page.evaluate("document.documentElement.scrollWidth")
            sections = page.evaluate(
                "Array.from(document.querySelectorAll('section.analysis h2'))"
                ".map(h => h.textContent)"
            )
            page.screenshot(path=png, full_page=True)
        finally:
            browser.close()
    print(f"sections: {sections}")
    print(f"images: {len(widths)}, natural widths {widths}; page width {scroll} px at 1280")
    print(f"console errors: {errors or 'none'}")
    ok = scroll <= 1280 and all(w > 0 for w in widths) and not errors
    print(f"wrote {png}" + ("" if ok else "; CHECK FAILED"))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))

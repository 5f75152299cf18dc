"""Open a report in headless Chromium (Debian's, through playwright: no browser download)
and check it as a user would see it."""
import math
import shutil

#: Chromium, even headless on a file:// page, looks names up and opens HTTPS
#: connections in the background (measured: 48 packets off the machine in one 3 s
#: launch; they made test_fault_isolation's off-loopback count 9 when the two tests
#: overlapped). Test traffic stays on this machine: no background services, every name
#: unresolvable, every connection to a closed local port (measured with these: 0).
OFFLINE = ('--disable-background-networking', '--disable-component-update',
           '--disable-domain-reliability', '--disable-sync', '--no-pings',
           '--disable-breakpad', '--dns-prefetch-disable', '--no-first-run',
           '--host-resolver-rules=MAP * ~NOTFOUND', '--proxy-server=127.0.0.1:9')


def check_report(path, bag_states):
    """Load ``path``; return (console errors, images (complete, width), animations checked).

    Every animation's slider is moved to a few frames and its drawn tip compared with the
    forward kinematics of ``bag_states[case](t)`` -> (q1, q2), the recorded pose at the
    time the page shows.
    """
    from playwright.sync_api import sync_playwright
    browser_path = shutil.which('chromium') or shutil.which('chromium-browser')
    assert browser_path, 'Debian chromium is missing (scripts/setup.sh test installs it)'
    errors, checked = [], []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=browser_path,
                                     args=['--no-sandbox', '--disable-gpu', *OFFLINE])
        # what ended the page if it ends early (seen once beside a busy core: "Target page,
        # context or browser has been closed" right after the load; cause not found in 55
        # runs of the same report beside one or two busy loops): said in the failure
        ended: list[str] = []
        browser.on('disconnected', lambda _: ended.append('the browser disconnected'))
        try:
            page = browser.new_page()
            page.on('crash', lambda _: ended.append('the page crashed (renderer)'))
            page.on('close', lambda _: ended.append('the page closed'))
            page.on('console', lambda m: errors.append(m.text) if m.type == 'error' else None)
            page.on('pageerror', lambda e: errors.append(str(e)))
            page.goto(f'file://{path}')
            page.wait_for_load_state('load')
            images = page.eval_on_selector_all(
                'img', 'els => els.map(e => [e.complete, e.naturalWidth])')
            for ident in page.eval_on_selector_all(
                    'script.arm-data', 'els => els.map(e => e.dataset.id)'):
                case = ident.removeprefix('anim-')
                frames = int(page.get_attribute(f'#{ident}-slider', 'max')) + 1
                for k in (0, frames // 3, frames - 1):
                    page.evaluate('([id, k]) => { const s = document.getElementById(id); '
                                  's.value = k; s.dispatchEvent(new Event("input")); }',
                                  [f'{ident}-slider', k])
                    t = float(page.get_attribute(f'#{ident}-time', 'data-time'))
                    cx = float(page.get_attribute(f'#{ident}-tip', 'cx'))
                    cy = float(page.get_attribute(f'#{ident}-tip', 'cy'))
                    q1, q2, l1, l2 = bag_states[case](t)
                    x = l1 * math.cos(q1) + l2 * math.cos(q1 + q2)
                    y = l1 * math.sin(q1) + l2 * math.sin(q1 + q2)
                    checked.append((case, t, abs(cx - x), abs(cy - y)))
            page.click(f'#{ident}-play')                 # the play button runs
            page.wait_for_timeout(200)
            moved = page.get_attribute(f'#{ident}-time', 'data-time')
        except Exception as err:
            if ended:
                raise AssertionError(f'Chromium ended early ({"; ".join(ended)}): '
                                     f'{err}') from err
            raise
        finally:
            browser.close()
    return errors, images, checked, moved

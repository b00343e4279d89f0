"""workcell.view.browser without starting a browser: the error when Debian's chromium is missing,
which requests count as off this host, and the camera in the URL. (In a real browser:
test/test_view_playback.py.)
"""
import types

import pytest

from workcell.view import browser


def test_a_missing_chromium_says_how_to_install_it(monkeypatch, tmp_path):
    monkeypatch.setattr(browser, "CHROMIUM", str(tmp_path / "chromium"))
    with pytest.raises(browser.BrowserError, match="chromium is missing: install Debian's chromium: tools/workcell setup"):
        with browser.launch():
            pass
    with pytest.raises(browser.BrowserError, match="install Debian's chromium"):
        browser.screenshot("http://127.0.0.1:1/", tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


def test_requests_off_host_lists_only_other_hosts():
    page = types.SimpleNamespace(workcell_requests=[
        "http://127.0.0.1:8080/", "ws://127.0.0.1:8080/", "http://localhost:8080/x.js", "http://[::1]:8080/",
        "data:image/png;base64,AAAA", "blob:http://127.0.0.1:8080/1234", "about:blank",
        "https://www.gstatic.com/draco/decoder.js", "http://192.168.1.5:8080/", "ws://example.org/socket"])
    assert browser.requests_off_host(page) == [
        "https://www.gstatic.com/draco/decoder.js", "http://192.168.1.5:8080/", "ws://example.org/socket"]


def test_the_camera_goes_into_viser_s_url_parameters():
    assert browser.camera_url("http://127.0.0.1:8080/", None) == "http://127.0.0.1:8080/"
    url = browser.camera_url("http://127.0.0.1:8080/?a=1", ((1.7, -1.5, 1.25), (0.35, 0, 0.4)))
    assert url == "http://127.0.0.1:8080/?a=1&initialCameraPosition=1.7,-1.5,1.25&initialCameraLookAt=0.35,0,0.4"

"""The leaderboard page in a real browser: headless Chromium driven by selenium opens it from
disk, sorts by a click on a column, filters the rows and follows a cell to its record, without
a console error."""

import os
import tempfile

import pytest

from report_tools import need

pytestmark = pytest.mark.integration

CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--window-size=1400,1000")


@pytest.fixture(scope="module")
def browser():
    chromium, driver = need("chromium", "chromedriver")
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        message = "selenium is not installed: pip install -r requirements.txt"
        if os.environ.get("VINEBENCH_REQUIRE_TOOLS") == "1":
            pytest.fail(message)
        pytest.skip(message)
    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    profile = tempfile.TemporaryDirectory(prefix="vinebench-chromium-")
    for flag in (*CHROMIUM_FLAGS, f"--user-data-dir={profile.name}"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    session = webdriver.Chrome(service=Service(driver), options=options)
    yield session
    session.quit()
    profile.cleanup()


def column_values(browser, title):
    from selenium.webdriver.common.by import By

    headers = [th.text.strip(" ▲▼") for th in browser.find_elements(By.CSS_SELECTOR, "#leaderboard thead th")]
    index = headers.index(title)
    rows = [r for r in browser.find_elements(By.CSS_SELECTOR, "#leaderboard tbody tr") if r.is_displayed()]
    cells = [r.find_elements(By.TAG_NAME, "td")[index] for r in rows]
    return cells


def test_the_leaderboard_sorts_filters_and_links_in_chromium(browser, sample_report):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    browser.set_window_size(1400, 1000)
    browser.get((sample_report / "index.html").as_uri())
    assert browser.title == "vinebench leaderboard"
    rows = browser.find_elements(By.CSS_SELECTOR, "#leaderboard tbody tr")
    assert len(rows) == 10

    def header(title):
        return next(th for th in browser.find_elements(By.CSS_SELECTOR, "#leaderboard thead th")
                    if th.text.strip(" ▲▼") == title)

    header("R@1").click()
    values = [float(c.get_attribute("data-value")) for c in column_values(browser, "R@1")]
    assert values == sorted(values, reverse=True) and values[0] > values[-1]
    assert header("R@1").get_attribute("aria-sort") == "descending"
    header("R@1").click()
    values = [float(c.get_attribute("data-value")) for c in column_values(browser, "R@1")]
    assert values == sorted(values)
    header("method").click()
    methods = [c.text for c in column_values(browser, "method")]
    assert methods == sorted(methods) and methods[0] == "minkunext+design3"

    Select(browser.find_element(By.ID, "filter-dataset")).select_by_value("blt")
    shown = [r for r in browser.find_elements(By.CSS_SELECTOR, "#leaderboard tbody tr") if r.is_displayed()]
    assert [r.get_attribute("data-dataset") for r in shown] == ["blt", "blt"]
    assert browser.find_element(By.ID, "shown").text == "2 of 10 records shown"
    Select(browser.find_element(By.ID, "filter-dataset")).select_by_value("")
    Select(browser.find_element(By.ID, "filter-family")).select_by_value("seasonal")
    Select(browser.find_element(By.ID, "filter-sensor")).select_by_value("livox")
    protocols = sorted(c.text for c in column_values(browser, "protocol"))
    assert protocols == ["tempo_livox_months", "tempo_livox_packages"]

    link = column_values(browser, "R@1")[0].find_element(By.TAG_NAME, "a")
    target = link.get_attribute("href").rsplit("#", 1)[1]
    link.click()
    assert browser.current_url.endswith(f"#{target}")
    section = browser.find_element(By.ID, target)
    for field in ("dataset fingerprint", "recipe", "weights hash", "vinebench", "date", "data"):
        assert field in section.text
    assert browser.execute_script("return document.querySelectorAll('figure img').length") == 10
    assert browser.execute_script(
        "return Array.from(document.images).every(i => i.complete && i.naturalWidth > 0)")
    errors = [e for e in browser.get_log("browser") if e["level"] in ("SEVERE", "WARNING")]
    assert errors == []


def test_the_text_filter_the_no_match_message_and_the_record_column(browser, sample_report):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    browser.set_window_size(1400, 900)
    browser.get((sample_report / "index.html").as_uri())
    box = browser.find_element(By.ID, "filter-text")
    box.send_keys("ZONES")
    protocols = {c.text for c in column_values(browser, "protocol")}
    assert protocols == {"blt_zones", "tempo_livox_zones"}
    assert not browser.find_element(By.ID, "no-match").is_displayed()
    Select(browser.find_element(By.ID, "filter-family")).select_by_value("seasonal")
    message = browser.find_element(By.ID, "no-match")
    assert message.is_displayed() and "protocol family = seasonal" in message.text
    assert "containing \u201cZONES\u201d" in message.text and "0 of 10" in browser.find_element(By.ID, "shown").text
    Select(browser.find_element(By.ID, "filter-family")).select_by_value("")
    box.clear()
    box.send_keys("x")  # an input event with the box holding one letter
    box.clear()
    next(th for th in browser.find_elements(By.CSS_SELECTOR, "#leaderboard thead th")
         if th.text.strip(" ▲▼") == "record").click()
    numbers = [int(c.get_attribute("data-value")) for c in column_values(browser, "record")]
    assert numbers == sorted(numbers, reverse=True) and numbers[0] == 10  # #10 before #9, as numbers
    link = column_values(browser, "file")[0].find_element(By.TAG_NAME, "a")
    assert link.get_attribute("href").startswith("file://") and link.get_attribute("href").endswith(".json")
    from pathlib import Path
    from urllib.parse import unquote, urlparse

    assert Path(unquote(urlparse(link.get_attribute("href")).path)).is_file()  # the record itself


@pytest.mark.parametrize("width, height", [(390, 844), (1400, 900)])
def test_banner_and_summary_come_before_any_figure_and_the_method_column_stays(
        browser, sample_report, tmp_path, width, height):
    from selenium.webdriver.common.by import By

    browser.set_window_size(width, height)
    browser.get((sample_report / "index.html").as_uri())
    inner = browser.execute_script("return window.innerWidth")
    assert (inner < 700) == (width < 700)  # the phone's layout at 390 px, the desktop's at 1400
    banner = browser.find_element(By.ID, "banner")
    assert "synthetic twin" in banner.text and "cpu" in banner.text
    assert browser.execute_script("return arguments[0].getBoundingClientRect().top", banner) < height / 3
    summary_top = browser.execute_script(
        "return document.getElementById('summary').getBoundingClientRect().top")
    assert summary_top < height * 0.8  # the summary starts on the first screen
    first_figure = browser.execute_script(
        "return document.querySelector('figure').getBoundingClientRect().top")
    summary_end = browser.execute_script(
        "return document.getElementById('summary').getBoundingClientRect().bottom")
    assert summary_end <= first_figure  # nothing to scroll past before the summary
    shot = tmp_path / f"page-{width}x{height}.png"
    assert browser.save_screenshot(str(shot)) and shot.stat().st_size > 10_000
    hint = browser.find_element(By.ID, "scroll-hint")
    method = browser.find_element(By.CSS_SELECTOR, "#leaderboard tbody tr td:first-child")
    if inner < 700:  # a phone: the numbers scroll under a method column that stays in place
        assert hint.is_displayed()
        before = method.rect["x"]
        browser.execute_script("document.getElementById('leaderboard-scroll').scrollLeft = 400")
        assert browser.execute_script("return document.getElementById('leaderboard-scroll').scrollLeft") > 0
        assert method.rect["x"] == before and method.is_displayed()
    else:
        assert not hint.is_displayed()

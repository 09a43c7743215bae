import pytest
import support  # noqa: F401  (registers the test nodes)

from shokunin.skills.motion.planning import seed_planners


@pytest.fixture(autouse=True)
def seeded_planners():
    """Every test plans from the same OMPL seed, as a run does from its own: a test's plans do
    not change from one run of the suite to the next."""
    seed_planners(0)


@pytest.fixture(scope="module")
def browser():
    """Headless Chromium through Selenium (Debian's chromium and chromium-driver), its console
    kept (``get_log("browser")``)."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = support.CHROMIUM
    for argument in ("--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1400,2000"):
        options.add_argument(argument)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(support.CHROMEDRIVER), options=options)
    yield driver
    driver.quit()

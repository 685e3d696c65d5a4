"""Start the inspector (viser + REST) on a dataset from Python and keep it open until Ctrl-C.

    .venv/bin/python examples/app_serve.py sessions/sample
Same as `ropetwin serve sessions/sample`; open the printed viser URL in a browser.
"""

from __future__ import annotations

import sys
import time

from app.launch import launch

if __name__ == "__main__":
    dataset = sys.argv[1] if len(sys.argv) > 1 else "sessions/sample"
    running = launch(dataset, host="127.0.0.1", port=8080, api_port=8081)
    print("inspector:", running.viser_url, " REST:", running.api_url + "/docs")
    try:
        while True:
            time.sleep(1)
    except KeyboardInterrupt:
        running.stop()

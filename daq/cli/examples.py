"""Examples shown at the end of every command's `--help`, in one place so that a test can parse
each of them against the command's real options (an example that no longer works fails it)."""

from __future__ import annotations

import click

EXAMPLES: dict[str, tuple[str, ...]] = {
    "agent keygen": ("daq agent keygen --out keys/campaign.key",),
    "agent serve": ("daq agent serve --config rx1-agent.yaml",
                    "daq agent serve --config rx1-agent.yaml --bind 0.0.0.0 -v"),
    "analyze": ("daq analyze runs/demo/table.parquet --json analysis.json --report report.html",
                "daq analyze archive/ --by campaign,route --workers 2"),
    "beacon send": ("daq beacon send --to 192.168.1.255:5005 --rate-hz 50 --tx-id 1",),
    "calibrate all": ("daq calibrate all --url /dev/ttyUSB0?baud=9600 --robot rx1",
                      "daq calibrate all --url /dev/ttyUSB0?baud=9600 --robot rx1 --resume",
                      "daq calibrate all --robot sim1 --truth sim --json"),
    "calibrate allan": ("daq calibrate allan --url /dev/ttyUSB0?baud=9600 --robot rx1 "
                        "--duration-s 7200",),
    "calibrate check": ("daq calibrate check --url /dev/ttyUSB0?baud=9600 --robot rx1 --n 20",
                        "daq calibrate check --robot sim1 --truth sim --nominal"),
    "calibrate drift-sign": ("daq calibrate drift-sign --url /dev/ttyUSB0?baud=9600 --robot rx1",),
    "calibrate gyro": ("daq calibrate gyro --url /dev/ttyUSB0?baud=9600 --robot rx1 --turns 5",),
    "calibrate rotation": ("daq calibrate rotation --url /dev/ttyUSB0?baud=9600 --robot rx1",),
    "calibrate straight": ("daq calibrate straight --url /dev/ttyUSB0?baud=9600 --robot rx1 "
                           "--distance-mm 3000 --runs 3",
                           "daq calibrate straight --robot sim1 --truth sim --apply --yes"),
    "calibrate umbmark": ("daq calibrate umbmark --url /dev/ttyUSB0?baud=9600 --robot rx1 "
                          "--side-mm 2000",),
    "campaign extend": ("daq campaign extend runs/<uid> --pairs 40 --rule variance --sim",),
    "campaign plan": ("daq campaign plan campaigns/basement-survey.yaml",
                      "daq campaign plan campaigns/demo.yaml --json"),
    "campaign resume": ("daq campaign resume runs/<uid>",
                        "daq campaign resume runs/<uid> --sim"),
    "campaign run": ("daq campaign run campaigns/demo.yaml --sim --out runs",
                     "daq campaign run campaigns/my-survey.yaml --out runs",
                     "daq campaign run campaigns/sweep-t-column.yaml --sim --agents --time-scale 10 "
                     "--out runs"),
    "campaign simulate": ("daq campaign simulate campaigns/demo.yaml --repeat 20 --out predict/",
                          "daq campaign simulate campaigns/basement-survey.yaml --repeat 8 "
                          "--routes 10,20,40,70 --workers 2",
                          "daq campaign simulate plan.yaml --repeat 50 --scheduler tcp://10.0.0.5:8786"),
    "demo": ("daq demo", "daq demo --out runs/demo --seed 3"),
    "export": ("daq export runs/demo/runs/<uid> --out table.csv",
               "daq export <uid-prefix> --root runs --out table.parquet",
               "daq export <uid> --dataset archive/"),
    "map reconstruct": ("daq map reconstruct table.parquet --method tv --out map/",),
    "map study": ("daq map study perimeter --out studies/ --workers 2",),
    "pioneer drive": ("daq pioneer drive --url socket://127.0.0.1:8101 --distance-mm 1000",
                      "daq pioneer drive --url /dev/ttyUSB0?baud=9600 --distance-mm -500 "
                      "--speed-mm-s 200 --tolerance-mm 20"),
    "pioneer info": ("daq pioneer info --url /dev/ttyUSB0?baud=9600",
                     "daq pioneer info --url socket://127.0.0.1:8101"),
    "pioneer monitor": ("daq pioneer monitor --url socket://127.0.0.1:8101",
                        "daq pioneer monitor --url /dev/ttyUSB0?baud=9600 --json --count 50"),
    "pioneer rotate": ("daq pioneer rotate --url socket://127.0.0.1:8101 --deg 90",
                       "daq pioneer rotate --url /dev/ttyUSB0?baud=9600 --deg -180 "
                       "--rot-speed-deg-s 45"),
    "rssi read": ("daq rssi read --source iw:wlan0 --count 10",
                  "daq rssi read --source radiotap:mon0 --format csv"),
    "runs list": ("daq runs list", "daq runs list --root runs/demo --json"),
    "runs show": ("daq runs show <uid-prefix>", "daq runs show runs/demo/runs/<uid> --json"),
    "servo info": ("daq servo info --url /dev/ttyACM0?baud=57600",),
    "servo set": ("daq servo set --url /dev/ttyACM0?baud=57600 --us 1500",
                  "daq servo set --url /dev/ttyACM0?baud=57600 --deg 30 "
                  "--calibration calibration/rx1.yaml"),
    "servo sweep": ("daq servo sweep --url /dev/ttyACM0?baud=57600 --from -90 --to 90 --step 15 "
                    "--calibration calibration/rx1.yaml",),
    "sim channel": ("daq sim channel --plan campaigns/demo.yaml --route route.csv --out table.csv",),
    "sim pioneer": ("daq sim pioneer --tcp 127.0.0.1:8101",
                    "daq sim pioneer --pty --time-scale 10 --seed 3 --errors robot.yaml"),
    "sim servo": ("daq sim servo --model",
                  "daq sim servo --model --tcp 127.0.0.1:0",
                  "daq sim servo --firmware firmware/build/servo.elf"),
}


def attach_examples(command: click.Command, path: str) -> click.Command:
    """Put the examples of `path` (and of its subcommands) into the commands' help epilogs."""
    lines = EXAMPLES.get(path)
    if lines and not command.epilog:
        command.epilog = "\b\nExamples:\n" + "\n".join(f"  {line}" for line in lines)
    if isinstance(command, click.Group):
        for name, sub in command.commands.items():
            attach_examples(sub, f"{path} {name}")
    return command

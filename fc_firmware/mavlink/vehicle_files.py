"""What the vehicle's MAVLink FTP server exposes (pure): its parameters and its logs, nothing else.

    /@PARAM/param.pck        the parameter table, packed (:mod:`.param_pack`; ``?withdefaults=1``)
    /log/<name>.ulg          the onboard logs as ULog (the log store's files, as LOG_ENTRY lists them)

A path is looked up in this tree only (PX4's ``/fs/microsd`` prefix is taken as its root): there
is no host path behind it, so no request reaches a file outside it. Listing ``/log`` asks the
store to refresh (convert the current onboard log) and lists the snapshot there is (FTP clients
time out within a second or two: MAVSDK); only while the first is being made is the listing
answered later.
"""
from __future__ import annotations

from fc_firmware.mavlink.ftp import NOT_READY, BytesNode, DirEntry, FileNode
from fc_firmware.mavlink.log_service import LogStore
from fc_firmware.mavlink import param_pack
from fc_firmware.parameters.params import ParamTable

PARAM_DIR, PARAM_FILE, LOG_DIR = "@PARAM", "param.pck", "log"


class VehicleFiles:
    def __init__(self, table: ParamTable, logs: LogStore) -> None:
        self.table = table
        self.logs = logs

    def _logs(self) -> dict[str, FileNode]:
        return {getattr(f, "name", f"log{i}.ulg"): f for i, f in enumerate(self.logs.files())}

    def listdir(self, path: tuple[str, ...], request: bool = True) -> list[DirEntry] | None | str:
        if path == ():
            return [DirEntry(PARAM_DIR), DirEntry(LOG_DIR)]
        if path == (PARAM_DIR,):
            return [DirEntry(PARAM_FILE, len(param_pack.pack(self.table)))]
        if path == (LOG_DIR,):
            if request and not self.logs.files():     # the first listing makes the snapshot; later ones
                self.logs.refresh()                    # serve it unchanged (a log list makes a new one),
                #                                        so a list, read, CRC sequence sees one file
            if self.logs.busy and not self.logs.files():
                return NOT_READY               # the first conversion: answered when it is done
            return [DirEntry(name, f.size) for name, f in self._logs().items()]
        return None

    def open(self, path: tuple[str, ...], query: str) -> FileNode | None:
        if path == (PARAM_DIR, PARAM_FILE):
            return BytesNode(param_pack.pack(self.table, with_defaults="withdefaults=1" in query.split("&")))
        if len(path) == 2 and path[0] == LOG_DIR:
            return self._logs().get(path[1])
        return None

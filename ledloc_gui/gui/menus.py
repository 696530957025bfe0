"""The window's menus and toolbar: every station action with its shortcut, STOP first."""

from __future__ import annotations

from PySide6 import QtCore, QtGui, QtWidgets

from ..hardware.sim.wafer import CHIP_TYPES
from .stage_panel import stop_button


def build_menus(win) -> None:
    mb = win.menuBar()
    file_menu = mb.addMenu("&File")
    open_img = file_menu.addAction("&Open image…")
    open_img.setShortcut(QtGui.QKeySequence.StandardKey.Open)
    open_img.triggered.connect(win._open_image_dialog)
    open_rec = file_menu.addAction("Open &recording…")
    open_rec.setToolTip("Replay a folder of recorded frames in place of the camera (their times and "
                        "table positions are shown in the status bar)")
    open_rec.triggered.connect(win._open_recording_dialog)
    win.back_action = file_menu.addAction("&Back to the live camera")
    win.back_action.setToolTip("Leave the recorded image or recording for the camera it stands in for")
    win.back_action.setEnabled(False)
    win.back_action.triggered.connect(win.back_to_camera)
    file_menu.addAction(win.recording.action)
    file_menu.addSeparator()
    quit_act = file_menu.addAction("&Quit")
    quit_act.setShortcut(QtGui.QKeySequence.StandardKey.Quit)
    quit_act.triggered.connect(win.close)

    st_menu = mb.addMenu("&Stage")
    win.stop_action = QtGui.QAction("STOP", win)
    win.stop_action.setShortcut(QtGui.QKeySequence(QtCore.Qt.Key.Key_Escape))
    win.stop_action.setShortcutContext(QtCore.Qt.ShortcutContext.ApplicationShortcut)
    win.stop_action.triggered.connect(win.stop_all)
    st_menu.addAction(win.stop_action)
    home = st_menu.addAction("&Home")
    home.setShortcut(QtGui.QKeySequence("Ctrl+H"))
    home.triggered.connect(lambda: win.stage_panel.home())
    unlock = st_menu.addAction("&Unlock")
    unlock.setShortcut(QtGui.QKeySequence("Ctrl+U"))
    st_menu.addSeparator()
    centre = st_menu.addAction("&Centre selected chip")
    # Return, and Enter of the number pad
    centre.setShortcuts([QtGui.QKeySequence(QtCore.Qt.Key.Key_Return), QtGui.QKeySequence(QtCore.Qt.Key.Key_Enter)])
    centre.triggered.connect(win.return_pressed)
    srun = st_menu.addAction("&S-order positioning run (25 chips)")
    srun.setShortcut(QtGui.QKeySequence("Ctrl+R"))
    srun.triggered.connect(lambda: win.actions_.s_order_run(5))
    far = st_menu.addAction("Positioning run, 25 chips &far from the localization point")
    far.setShortcut(QtGui.QKeySequence("Ctrl+Shift+F"))
    far.setToolTip("The 25 chips farthest from the localization point, where a calibration's errors are "
                   "largest (the paper's Fig. 21)")
    far.triggered.connect(lambda: win.actions_.s_order_run(5, far=True))
    if win.devices.station is not None:          # the simulated station: what a real one lives through
        swap = st_menu.addAction("Simulate a &wafer swap")
        swap.setToolTip("A new wafer and a re-zoomed lens, as after a real swap: try the drift watch and "
                        "the recalibration")
        swap.triggered.connect(lambda: win.actions_.simulate_wafer_swap())
        # a swap to a wafer of other chips (the paper's Fig. 20: 35 mil after 25 mil)
        other = st_menu.addMenu("Simulate a wafer swap &to other chips")
        for name, chip in CHIP_TYPES.items():
            a = other.addAction(f"{name.replace('mil', ' mil')} chips ({chip.width_um:g} x {chip.height_um:g} µm)")
            a.setToolTip(f"A new wafer of {name} chips and a re-zoomed lens; the {name} recipe is taken up "
                         "when there is one")
            a.triggered.connect(lambda _=False, n=name: win.actions_.simulate_wafer_swap(n))
    st_menu.addSeparator()
    hw = st_menu.addAction("Hardware &settings…")
    hw.triggered.connect(win.open_hardware_dialog)
    unlock.triggered.connect(lambda: win.stage_panel.unlock())

    view_menu = mb.addMenu("&View")
    win.overlay_action = view_menu.addAction("Chip &overlay")
    win.overlay_action.setCheckable(True)
    win.overlay_action.setChecked(True)
    win.overlay_action.setShortcut(QtGui.QKeySequence("O"))
    win.overlay_action.toggled.connect(win._overlay_toggled)
    fit = view_menu.addAction("&Fit image")
    fit.setShortcut(QtGui.QKeySequence("Ctrl+0"))
    fit.triggered.connect(win.live.fit_image)
    view_menu.addSeparator()
    for d in (win.stage_dock, win.camera_dock, win.log_dock, win.errors_dock, win.inspection_dock):
        view_menu.addAction(d.toggleViewAction())

    win.calibration_menu = mb.addMenu("&Calibration")     # filled by CalibrationActions
    help_menu = mb.addMenu("&Help")
    about = help_menu.addAction("&About ledloc")
    about.triggered.connect(win.show_about)

    tb = win.addToolBar("Station")
    tb.setObjectName("stationToolbar")
    tb.setMovable(False)
    win.toolbar_stop = stop_button(tb)
    win.toolbar_stop.clicked.connect(win.stop_all)
    tb.addWidget(win.toolbar_stop)
    tb.addSeparator()
    tb.addAction(home)
    tb.addAction(unlock)
    tb.addAction(fit)
    tb.addAction(win.overlay_action)
    tb.addAction(srun)
    # fixed sizes, never hidden: a toolbar that changes its layout re-lays the whole window,
    # which costs the GUI thread tens of milliseconds at the end of every job
    win.progress_bar = QtWidgets.QProgressBar()
    win.progress_bar.setFixedWidth(220)
    win.progress_bar.setEnabled(False)
    win.progress_label = QtWidgets.QLabel("")
    win.progress_label.setFixedWidth(360)
    tb.addSeparator()
    tb.addWidget(win.progress_label)
    tb.addWidget(win.progress_bar)
    cancel = win.cancel_action = QtGui.QAction("Cancel job", win)
    cancel.setToolTip("End the running job (S-order run, centring, a wizard step) and stop the table; "
                      "STOP stops every motion, a go-to or homing too")
    cancel.setEnabled(False)                  # only while a job runs: it said nothing otherwise
    cancel.triggered.connect(lambda: win.actions_.cancel())
    tb.addAction(cancel)

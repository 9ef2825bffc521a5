"""The project browser: the motion database as a tree (subject → trial → derived trials).

Rows come from :meth:`gaitlab.database.project.Project.trials` (one query for the whole
project), the subjects' masses from :meth:`~gaitlab.database.project.Project.subjects`
and the analysis status from :meth:`~gaitlab.database.project.Project.analyses`.  A
derived trial (retargeted, interpolated, resynthesized) sits under the first trial it
was made from.  The filter box matches any column (name, kind, subject, tags...) and
keeps the parents of a match visible.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from PySide6.QtCore import QEvent, QModelIndex, QSortFilterProxyModel, Qt, Signal
from PySide6.QtGui import QAction, QKeyEvent, QStandardItem, QStandardItemModel
from PySide6.QtWidgets import (
    QAbstractItemView,
    QHeaderView,
    QInputDialog,
    QLineEdit,
    QMenu,
    QMessageBox,
    QTreeView,
    QVBoxLayout,
    QWidget,
)

from gaitlab.database.project import AnalysisRecord, Project, TrialRecord
from gaitlab.errors import GaitlabError

__all__ = ["ProjectBrowser", "COLUMNS", "TRIAL_ID_ROLE", "grf_error_text", "trial_mass_kg"]

#: Column titles, in order.
COLUMNS = ("Trial", "Kind", "Frames", "Rate (Hz)", "Mass (kg)", "Plates", "Analysis",
           "GRF error", "Tags")
#: Item data role holding a trial's id (None on a subject row).
TRIAL_ID_ROLE = Qt.ItemDataRole.UserRole + 1
_SORT_ROLE = Qt.ItemDataRole.UserRole + 2
_NO_SUBJECT = "(no subject)"


def grf_error_text(summary: dict[str, Any]) -> str:
    """The "GRF error" column: how far the GRF estimated from the kinematics is from the
    plates, from the analysis' summary as stored in the index.

    ``grf_rmse_n_per_kg`` (side -> component -> RMSE, N/kg; what
    :func:`gaitlab.analysis.trial.analyze_trial` stores): the vertical RMSE, the mean of
    the feet compared.  Else, first found: ``grf_relative_rmse`` (a fraction, shown in
    %), ``grf_rmse_n`` (N), ``grf_rmse_bw`` (body weights).  Anything else: empty.
    """
    per = summary.get("grf_rmse_n_per_kg")
    if isinstance(per, dict):
        vals = [c.get("vertical") for c in per.values() if isinstance(c, dict)]
        vals = [float(v) for v in vals if isinstance(v, int | float) and math.isfinite(v)]
        if vals:
            return f"{sum(vals) / len(vals):.2f} N/kg"
    for key, fmt in (("grf_relative_rmse", lambda v: f"{100 * v:.1f} %"),
                     ("grf_rmse_n", lambda v: f"{v:.0f} N"),
                     ("grf_rmse_bw", lambda v: f"{v:.3f} BW")):
        v = summary.get(key)
        if isinstance(v, int | float) and math.isfinite(v):
            return fmt(float(v))
    return ""


def trial_mass_kg(rec: TrialRecord, subject_mass: dict[int, float | None]) -> float | None:
    """The mass shown for a trial: its subject's, else the one its file gives; a
    resynthesis' own target character's first (it need not weigh what its subject does)."""
    target = (rec.parameters or {}).get("target") if rec.is_derived else None
    if isinstance(target, dict) and isinstance(target.get("mass_kg"), int | float):
        return float(target["mass_kg"])
    if rec.subject_id is not None and subject_mass.get(rec.subject_id) is not None:
        return subject_mass[rec.subject_id]
    m = rec.metadata.get("file_mass_kg")
    return float(m) if isinstance(m, int | float) else None


class _Tree(QTreeView):
    """A tree that keeps its navigation keys when the window uses them as shortcuts."""

    _OWN_KEYS = {Qt.Key.Key_Up, Qt.Key.Key_Down, Qt.Key.Key_Left, Qt.Key.Key_Right,
                 Qt.Key.Key_Home, Qt.Key.Key_End, Qt.Key.Key_PageUp, Qt.Key.Key_PageDown}

    def event(self, e: QEvent) -> bool:
        if e.type() == QEvent.Type.ShortcutOverride and isinstance(e, QKeyEvent) \
                and e.key() in self._OWN_KEYS:
            e.accept()
            return True
        return super().event(e)


class ProjectBrowser(QWidget):
    """The tree of a project's trials, with a filter box and context actions."""

    #: a trial was opened (double click, Enter or "Open")
    trial_activated = Signal(int)
    #: the user asks to analyse these trials
    analyse_requested = Signal(list)
    #: the user asks to compare these trials
    compare_requested = Signal(list)
    #: the user asks to export this trial
    export_requested = Signal(int)
    #: the project changed through the browser (tag, delete)
    project_changed = Signal()
    #: a one-line message for the status bar
    message = Signal(str)

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.project: Project | None = None
        self._trial_items: dict[int, QStandardItem] = {}
        self.model = QStandardItemModel(0, len(COLUMNS), self)
        self.model.setHorizontalHeaderLabels(list(COLUMNS))
        self.model.horizontalHeaderItem(COLUMNS.index("GRF error")).setToolTip(
            "GRF estimated from the kinematics against the plates: vertical RMSE per kg "
            "of body mass, mean of the feet (latest analysis)")
        self.proxy = QSortFilterProxyModel(self)
        self.proxy.setSourceModel(self.model)
        self.proxy.setRecursiveFilteringEnabled(True)
        self.proxy.setFilterKeyColumn(-1)
        self.proxy.setFilterCaseSensitivity(Qt.CaseSensitivity.CaseInsensitive)
        self.proxy.setSortRole(_SORT_ROLE)

        self.filter_box = QLineEdit(self)
        self.filter_box.setPlaceholderText("Filter trials (name, kind, subject, tag…)")
        self.filter_box.setClearButtonEnabled(True)
        self.filter_box.textChanged.connect(self.set_filter)

        self.tree = _Tree(self)
        self.tree.setModel(self.proxy)
        self.tree.setSelectionMode(QAbstractItemView.SelectionMode.ExtendedSelection)
        self.tree.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.tree.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.tree.setUniformRowHeights(True)
        self.tree.setAlternatingRowColors(True)
        self.tree.setSortingEnabled(True)
        self.tree.sortByColumn(0, Qt.SortOrder.AscendingOrder)
        self.tree.setContextMenuPolicy(Qt.ContextMenuPolicy.CustomContextMenu)
        self.tree.customContextMenuRequested.connect(self._context_menu)
        self.tree.activated.connect(self._on_activated)
        header = self.tree.header()
        header.setStretchLastSection(True)
        header.setSectionResizeMode(QHeaderView.ResizeMode.Interactive)

        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.setSpacing(3)
        layout.addWidget(self.filter_box)
        layout.addWidget(self.tree)

    # ------------------------------------------------------------------ contents

    def set_project(self, project: Project | None) -> None:
        """Show ``project`` (None: empty)."""
        self.project = project
        self.refresh()

    def refresh(self) -> None:
        """Re-read the project's trials (keeps the filter and the selection by id)."""
        selected = self.selected_trial_ids()
        self.tree.setSortingEnabled(False)
        self.model.removeRows(0, self.model.rowCount())
        self._trial_items: dict[int, QStandardItem] = {}
        if self.project is not None:
            self._fill(self.project)
        self.tree.setSortingEnabled(True)
        self.tree.expandToDepth(0)
        for c in range(1, len(COLUMNS)):
            self.tree.resizeColumnToContents(c)
        self.tree.setColumnWidth(0, max(self.tree.columnWidth(0), 190))
        self.select_trials(selected)

    def _fill(self, project: Project) -> None:
        trials = project.trials()
        subject_mass = {s.id: s.mass_kg for s in project.subjects()}
        latest: dict[int, AnalysisRecord] = {}
        for a in project.analyses():  # oldest first: the last one per trial wins
            latest[a.trial_id] = a
        by_id = {t.id: t for t in trials}
        root = self.model.invisibleRootItem()
        subject_items: dict[str, QStandardItem] = {}
        trial_items: dict[int, QStandardItem] = {}

        def subject_item(name: str | None) -> QStandardItem:
            key = name or _NO_SUBJECT
            if key not in subject_items:
                row = [QStandardItem(key)] + [QStandardItem("") for _ in COLUMNS[1:]]
                row[0].setData(None, TRIAL_ID_ROLE)
                row[0].setData(key.lower(), _SORT_ROLE)
                f = row[0].font()
                f.setBold(True)
                row[0].setFont(f)
                for it in row:
                    it.setEditable(False)
                root.appendRow(row)
                subject_items[key] = row[0]
            return subject_items[key]

        # parents before children: ids grow with creation, and a parent is older
        for t in sorted(trials, key=lambda r: r.id):
            row = self._trial_row(t, subject_mass, latest.get(t.id))
            parent = None
            if t.parents and t.parents[0] in trial_items:
                parent = trial_items[t.parents[0]]
            elif t.parents and t.parents[0] in by_id:
                parent = None  # parent listed later (should not happen): under the subject
            (parent or subject_item(t.subject)).appendRow(row)
            trial_items[t.id] = row[0]
        self._trial_items = trial_items

    @staticmethod
    def _cell(text: str, sort: Any, tip: str | None = None,
              align_right: bool = False) -> QStandardItem:
        it = QStandardItem(text)
        it.setEditable(False)
        it.setData(sort, _SORT_ROLE)
        if tip:
            it.setToolTip(tip)
        if align_right:
            it.setTextAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
        return it

    def _trial_row(self, t: TrialRecord, subject_mass: dict[int, float | None],
                   analysis: AnalysisRecord | None) -> list[QStandardItem]:
        mass = trial_mass_kg(t, subject_mass)
        warn = t.warnings
        tip = f"{t.name}\n{t.source_path or 'derived from ' + ', '.join(map(str, t.parents))}"
        if warn:
            tip += "\n\nwarnings:\n" + "\n".join(f"• {w}" for w in warn)
        status = analysis.status if analysis is not None else "not analysed"
        err = grf_error_text(analysis.summary) if analysis is not None else ""
        row = [
            self._cell(t.name, t.name.lower(), tip),
            self._cell(t.kind, t.kind),
            self._cell(str(t.frames), t.frames, align_right=True),
            self._cell(f"{t.rate_hz:g}" if t.rate_hz else "–", t.rate_hz or 0.0,
                       align_right=True),
            self._cell(f"{mass:.1f}" if mass is not None else "–", mass or 0.0,
                       align_right=True),
            self._cell(str(t.n_plates), t.n_plates, align_right=True),
            self._cell(status, status),
            self._cell(err, err),
            self._cell(", ".join(t.tags), ", ".join(t.tags)),
        ]
        row[0].setData(t.id, TRIAL_ID_ROLE)
        if warn:
            row[0].setText(f"{t.name}  ⚠")
        return row

    # ------------------------------------------------------------------ queries

    def trial_count(self) -> int:
        """Number of trial rows in the tree (filter ignored)."""
        return len(self._trial_items)

    def visible_trial_ids(self) -> list[int]:
        """The trials that pass the filter, in tree order."""
        out: list[int] = []

        def walk(parent: QModelIndex) -> None:
            for r in range(self.proxy.rowCount(parent)):
                idx = self.proxy.index(r, 0, parent)
                tid = idx.data(TRIAL_ID_ROLE)
                if tid is not None:
                    out.append(int(tid))
                walk(idx)

        walk(QModelIndex())
        return out

    def selected_trial_ids(self) -> list[int]:
        ids = []
        for idx in self.tree.selectionModel().selectedRows(0) if self.tree.selectionModel() \
                else []:
            tid = idx.data(TRIAL_ID_ROLE)
            if tid is not None:
                ids.append(int(tid))
        return ids

    def _proxy_index_of(self, trial_id: int) -> QModelIndex:
        item = self._trial_items.get(trial_id)
        if item is None:
            return QModelIndex()
        return self.proxy.mapFromSource(item.index())

    def select_trials(self, ids: Iterable[int]) -> None:
        sm = self.tree.selectionModel()
        sm.clearSelection()
        first = None
        for tid in ids:
            idx = self._proxy_index_of(tid)
            if idx.isValid():
                sm.select(idx, sm.SelectionFlag.Select | sm.SelectionFlag.Rows)
                first = first or idx
        if first is not None:
            self.tree.scrollTo(first)

    def set_filter(self, text: str) -> None:
        self.proxy.setFilterFixedString(text)
        if text:
            self.tree.expandAll()
        if self.filter_box.text() != text:
            self.filter_box.setText(text)

    def open_trial(self, trial_id: int) -> None:
        """Select ``trial_id`` and emit :attr:`trial_activated` for it."""
        self.select_trials([trial_id])
        self.trial_activated.emit(int(trial_id))

    # ------------------------------------------------------------------ actions

    def _on_activated(self, idx: QModelIndex) -> None:
        tid = idx.siblingAtColumn(0).data(TRIAL_ID_ROLE)
        if tid is not None:
            self.trial_activated.emit(int(tid))

    def _context_menu(self, pos) -> None:
        idx = self.tree.indexAt(pos)
        ids = self.selected_trial_ids()
        tid = idx.siblingAtColumn(0).data(TRIAL_ID_ROLE) if idx.isValid() else None
        if tid is not None and int(tid) not in ids:
            ids = [int(tid)]
            self.select_trials(ids)
        menu = self.build_menu(ids)
        menu.exec(self.tree.viewport().mapToGlobal(pos))

    def build_menu(self, ids: list[int]) -> QMenu:
        """The context menu for the trials ``ids`` (exposed for tests and the menu bar)."""
        menu = QMenu(self)
        one = len(ids) == 1

        def add(text: str, slot, enabled: bool = True) -> QAction:
            a = menu.addAction(text)
            a.setEnabled(enabled)
            a.triggered.connect(slot)
            return a

        add("Open", lambda: self.trial_activated.emit(ids[0]), one)
        add("Analyse…", lambda: self.analyse_requested.emit(list(ids)), bool(ids))
        add("Compare", lambda: self.compare_requested.emit(list(ids)), len(ids) >= 2)
        add("Export…", lambda: self.export_requested.emit(ids[0]), one)
        menu.addSeparator()
        add("Add tag…", lambda: self._add_tag(ids), bool(ids))
        tags = sorted({tag for t in ids for tag in self._tags_of(t)})
        remove = menu.addMenu("Remove tag")
        remove.setEnabled(bool(tags))
        for tag in tags:
            remove.addAction(tag).triggered.connect(
                lambda _=False, tag=tag: self._remove_tag(ids, tag))
        menu.addSeparator()
        derived = [t for t in ids if self._is_derived(t)]
        add("Delete derived trial…", lambda: self.delete_trials(derived),
            bool(derived) and len(derived) == len(ids))
        return menu

    def _tags_of(self, trial_id: int) -> tuple[str, ...]:
        if self.project is None:
            return ()
        try:
            return self.project.trial(trial_id).tags
        except GaitlabError:
            return ()

    def _is_derived(self, trial_id: int) -> bool:
        if self.project is None:
            return False
        try:
            return self.project.trial(trial_id).is_derived
        except GaitlabError:
            return False

    def _add_tag(self, ids: list[int]) -> None:
        tag, ok = QInputDialog.getText(self, "Add tag", "Tag:")
        if ok and tag.strip():
            self.add_tag(ids, tag.strip())

    def add_tag(self, ids: list[int], tag: str) -> None:
        """Tag the trials ``ids`` (errors go to :attr:`message`)."""
        if self.project is None:
            return
        try:
            for t in ids:
                self.project.add_tag(t, tag)
        except GaitlabError as e:
            self.message.emit(str(e))
        self.refresh()
        self.project_changed.emit()

    def _remove_tag(self, ids: list[int], tag: str) -> None:
        if self.project is None:
            return
        try:
            for t in ids:
                self.project.remove_tag(t, tag)
        except GaitlabError as e:
            self.message.emit(str(e))
        self.refresh()
        self.project_changed.emit()

    def delete_trials(self, ids: list[int], *, confirm: bool = True) -> bool:
        """Delete derived trials after asking; capture trials are never deleted."""
        if self.project is None or not ids:
            return False
        names = ", ".join(self.project.trial(t).name for t in ids)
        if confirm:
            answer = QMessageBox.question(
                self, "Delete derived trials",
                f"Delete {names}?\n\nTheir arrays and analyses are removed; the imported "
                "originals are never touched.",
                QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No,
                QMessageBox.StandardButton.No,
            )
            if answer != QMessageBox.StandardButton.Yes:
                return False
        ok = True
        for t in sorted(ids, reverse=True):  # children (newer) before their parents
            try:
                self.project.delete_trial(t)
            except GaitlabError as e:
                self.message.emit(str(e))
                ok = False
        self.refresh()
        self.project_changed.emit()
        return ok

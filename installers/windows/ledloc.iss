; Inno Setup script: the Windows installer of the ledloc station software.
;
;   iscc /DAppVersion=0.1.0 installers\windows\ledloc.iss
;
; It packs the one-folder bundle dist\ledloc-<version>\ made by installers\ledloc.spec
; (run installers\windows\build.ps1 for the whole chain) into
; dist\ledloc-<version>-windows-x64-setup.exe, which installs it under Program Files (or,
; when the operator chooses "only for me", under the user's own programs folder) with a
; Start-menu entry and an uninstaller. Needs Inno Setup 6.3 or newer.
;
; Without /DAppVersion the version below is used; tests/test_installers.py checks that it
; is the version in pyproject.toml.

#ifndef AppVersion
  #define AppVersion "0.1.0"
#endif
; the version as up to four numbers, for the Windows version resource of Setup
#ifndef NumericVersion
  #define NumericVersion AppVersion
#endif
#define AppName "ledloc"
#define AppPublisher "ledloc"
#define GuiExe "ledloc-gui.exe"
#define BundleDir AddBackslash(SourcePath) + "..\..\dist\ledloc-" + AppVersion

#if VER < EncodeVer(6, 3, 0)
  #error Inno Setup 6.3 or newer is needed (x64compatible architecture identifier)
#endif
#ifnexist AddBackslash(BundleDir) + GuiExe
  #error The bundle is missing: build it first (installers\windows\build.ps1)
#endif

[Setup]
; The AppId names the uninstall registry key: never change it, or updates no longer find
; the installed copy. "{{" is a literal "{".
AppId={{76F08EFF-B397-4CB8-AC02-D3CCF17BD44D}
AppName={#AppName}
AppVersion={#AppVersion}
AppVerName={#AppName} {#AppVersion}
AppPublisher={#AppPublisher}
AppComments=Station software of the LED-chip visual localization system
VersionInfoVersion={#NumericVersion}
; {autopf}: Program Files in administrative install mode, the user's programs folder otherwise
DefaultDirName={autopf}\{#AppName}
DisableProgramGroupPage=yes
PrivilegesRequired=admin
PrivilegesRequiredOverridesAllowed=dialog
; 64-bit Python and Qt: 64-bit Windows only, installed in 64-bit mode
ArchitecturesAllowed=x64compatible
ArchitecturesInstallIn64BitMode=x64compatible
MinVersion=10.0
OutputDir=..\..\dist
OutputBaseFilename=ledloc-{#AppVersion}-windows-x64-setup
SetupIconFile=..\..\resources\ledloc.ico
UninstallDisplayIcon={app}\{#GuiExe}
UninstallDisplayName={#AppName} {#AppVersion}
Compression=lzma2
SolidCompression=yes
WizardStyle=modern
; an operator may have the station open: Setup offers to close it (Restart Manager)
CloseApplications=yes
RestartApplications=no

[Languages]
Name: "english"; MessagesFile: "compiler:Default.isl"

[Tasks]
Name: "desktopicon"; Description: "{cm:CreateDesktopIcon}"; GroupDescription: "{cm:AdditionalIcons}"; Flags: unchecked

[InstallDelete]
; an update replaces the whole library folder, so no file of an older bundle is left behind
Type: filesandordirs; Name: "{app}\_internal"

[Files]
Source: "{#BundleDir}\*"; DestDir: "{app}"; Flags: ignoreversion recursesubdirs createallsubdirs

[Icons]
Name: "{autoprograms}\{#AppName}"; Filename: "{app}\{#GuiExe}"; WorkingDir: "{app}"; Comment: "ledloc station: live view, stage control, calibration"
Name: "{autoprograms}\{#AppName} (simulated station)"; Filename: "{app}\{#GuiExe}"; Parameters: "--sim"; WorkingDir: "{app}"; Comment: "ledloc on the simulated station"
Name: "{autodesktop}\{#AppName}"; Filename: "{app}\{#GuiExe}"; WorkingDir: "{app}"; Tasks: desktopicon

[Run]
Filename: "{app}\{#GuiExe}"; Description: "{cm:LaunchProgram,{#AppName}}"; Flags: nowait postinstall skipifsilent

[UninstallDelete]
; files the program may leave in its own folder; settings and measurements live in the
; user's profile and are kept
Type: filesandordirs; Name: "{app}\_internal"
Type: dirifempty; Name: "{app}"

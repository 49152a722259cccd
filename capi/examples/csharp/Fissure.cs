// The Fissure runtime from C# through P/Invoke (capi/include/fissure.h). A single file: drop it
// into a Unity project's Assets/ with the native library (libfissure_capi.so, fissure_capi.dll or
// libfissure_capi.dylib) in Assets/Plugins/. Every call checks the status and throws
// FissureException with the library's message.
//
// Frames: Fissure is right-handed, SI (metres, newtons), in the axes of the mesh the scenario
// meshed (z up for the built-in scenes and for FreeSurfer/RAS brain surfaces). Unity is
// left-handed with y up: Frame.ToUnityPosition and Frame.ToUnityRotation swap y and z, which
// converts both handedness and up axis for a z-up scene (scale metres as the project needs).
using System;
using System.Runtime.InteropServices;

namespace Fissure
{
    public enum Status { Ok = 0, Argument = 1, Load = 2, Step = 3, Unsupported = 4, Panic = 5 }

    [StructLayout(LayoutKind.Sequential)]
    public struct Vec3d { public double X, Y, Z; public Vec3d(double x, double y, double z) { X = x; Y = y; Z = z; } }

    /// <summary>A unit quaternion w, x, y, z.</summary>
    [StructLayout(LayoutKind.Sequential)]
    public struct Quatd { public double W, X, Y, Z; }

    /// <summary>Blade centre (metres) and orientation (length along local x, thickness along local z).</summary>
    [StructLayout(LayoutKind.Sequential)]
    public struct Pose { public Vec3d Position; public Quatd Orientation; }

    [StructLayout(LayoutKind.Sequential)]
    public struct Wrench { public Vec3d Force; public Vec3d Torque; }

    [StructLayout(LayoutKind.Sequential)]
    public struct Blade { public double Length, Width, Thickness, EdgeRadius; }

    [StructLayout(LayoutKind.Sequential)]
    public struct SceneInfo
    {
        public ulong NumNodes, NumTets, NumInstruments, NumGroups;
        public uint HasFracture, Backend;
        public double Dt, Time;
    }

    [StructLayout(LayoutKind.Sequential)]
    public struct StepReport
    {
        public ulong Step; public double Time, StepMs;
        public ulong CgIterations; public double RelResidual; public uint Converged, InvertedElements;
        public double MaxDisplacement;
        public ulong ContactNodes, Captured, Released, RemovedElements, RemovedTotal;
        public uint BoundaryChanged, Reserved;
    }

    [StructLayout(LayoutKind.Sequential)]
    public struct DeviceLimits { public double MaxForce, MaxStiffness, MaxTorque, MaxRotationalStiffness; }

    public class FissureException : Exception { public FissureException(string m) : base(m) { } }

    public static class Native
    {
        const string Lib = "fissure_capi";
        [DllImport(Lib)] public static extern IntPtr fissure_version();
        [DllImport(Lib)] public static extern IntPtr fissure_last_error();
        [DllImport(Lib)] public static extern Status fissure_open(byte[] path, uint backend, out IntPtr scene);
        [DllImport(Lib)] public static extern void fissure_free(IntPtr scene);
        [DllImport(Lib)] public static extern IntPtr fissure_backend_message(IntPtr scene);
        [DllImport(Lib)] public static extern Status fissure_info(IntPtr scene, out SceneInfo info);
        [DllImport(Lib)] public static extern Status fissure_instrument_name(IntPtr scene, ulong i, out IntPtr name);
        [DllImport(Lib)] public static extern Status fissure_instrument_index(IntPtr scene, byte[] name, out ulong i);
        [DllImport(Lib)] public static extern Status fissure_instrument_blade(IntPtr scene, ulong i, out Blade blade);
        [DllImport(Lib)] public static extern Status fissure_instrument_pose(IntPtr scene, ulong i, out Pose pose);
        [DllImport(Lib)] public static extern Status fissure_scripted_pose(IntPtr scene, ulong i, double t, out Pose pose);
        [DllImport(Lib)] public static extern Status fissure_set_instrument_pose(IntPtr scene, ulong i, ref Pose pose);
        [DllImport(Lib)] public static extern Status fissure_step(IntPtr scene, out StepReport report);
        [DllImport(Lib)] public static extern Status fissure_instrument_wrench(IntPtr scene, ulong i, out Wrench w);
        [DllImport(Lib)] public static extern Status fissure_copy_positions(IntPtr scene, double[] dst, ulong capacity);
        [DllImport(Lib)] public static extern Status fissure_boundary(IntPtr scene, out IntPtr tris, out IntPtr region, out ulong count, out ulong version);
        [DllImport(Lib)] public static extern Status fissure_removed_elements(IntPtr scene, out IntPtr ids, out ulong count);
        [DllImport(Lib)] public static extern Status fissure_haptics_start(IntPtr scene, ulong i, ref DeviceLimits limits, out IntPtr haptics);
        [DllImport(Lib)] public static extern Status fissure_haptics_sample(IntPtr haptics, double t, ref Pose pose, out Wrench w);
        [DllImport(Lib)] public static extern void fissure_haptics_free(IntPtr haptics);

        public static string Utf8(IntPtr p)
        {
            if (p == IntPtr.Zero) return null;
            int n = 0;
            while (Marshal.ReadByte(p, n) != 0) n++;
            var bytes = new byte[n];
            Marshal.Copy(p, bytes, 0, n);
            return System.Text.Encoding.UTF8.GetString(bytes);
        }

        public static byte[] CString(string s) => System.Text.Encoding.UTF8.GetBytes(s + "\0");

        public static void Check(Status s, string what)
        {
            if (s != Status.Ok) throw new FissureException(what + " (" + s + "): " + Utf8(fissure_last_error()));
        }
    }

    /// <summary>An open scene. Not thread-safe: call it from one thread at a time.</summary>
    public sealed class Scene : IDisposable
    {
        IntPtr handle;
        public SceneInfo Info;

        /// <summary>A package (.fsp), a scenario source (.toml) or a built-in scene's name; backend 0 CPU, 1 GPU.</summary>
        public Scene(string path, uint backend = 0)
        {
            Native.Check(Native.fissure_open(Native.CString(path), backend, out handle), "fissure_open");
            Native.Check(Native.fissure_info(handle, out Info), "fissure_info");
        }

        public string InstrumentName(ulong i)
        {
            Native.Check(Native.fissure_instrument_name(handle, i, out IntPtr p), "fissure_instrument_name");
            return Native.Utf8(p);
        }

        public Pose ScriptedPose(ulong i, double t)
        {
            Native.Check(Native.fissure_scripted_pose(handle, i, t, out Pose p), "fissure_scripted_pose");
            return p;
        }

        /// <summary>Drive instrument i live: it reaches this pose at the end of the next step.</summary>
        public void SetInstrumentPose(ulong i, Pose p) =>
            Native.Check(Native.fissure_set_instrument_pose(handle, i, ref p), "fissure_set_instrument_pose");

        public StepReport Step()
        {
            Native.Check(Native.fissure_step(handle, out StepReport r), "fissure_step");
            Info.Time = r.Time;
            return r;
        }

        /// <summary>The force the tissue exerted on instrument i in the last step (what the surgeon feels).</summary>
        public Wrench InstrumentWrench(ulong i)
        {
            Native.Check(Native.fissure_instrument_wrench(handle, i, out Wrench w), "fissure_instrument_wrench");
            return w;
        }

        /// <summary>Node positions into dst (3 doubles per node, metres).</summary>
        public void CopyPositions(double[] dst) =>
            Native.Check(Native.fissure_copy_positions(handle, dst, (ulong)dst.Length), "fissure_copy_positions");

        /// <summary>The boundary triangles now (3 node indices each, counter-clockwise from outside) and their region ids.</summary>
        public (int[] triangles, int[] regions, ulong version) Boundary()
        {
            Native.Check(Native.fissure_boundary(handle, out IntPtr t, out IntPtr r, out ulong n, out ulong v), "fissure_boundary");
            var tris = new int[3 * (int)n];
            var regions = new int[(int)n];
            Marshal.Copy(t, tris, 0, tris.Length);
            Marshal.Copy(r, regions, 0, regions.Length);
            return (tris, regions, v);
        }

        /// <summary>Instrument i's pose now (where the last step left it).</summary>
        public Pose InstrumentPose(ulong i)
        {
            Native.Check(Native.fissure_instrument_pose(handle, i, out Pose p), "fissure_instrument_pose");
            return p;
        }

        /// <summary>The elements the last step removed (fracture).</summary>
        public int[] RemovedElements()
        {
            Native.Check(Native.fissure_removed_elements(handle, out IntPtr ids, out ulong n), "fissure_removed_elements");
            var a = new int[(int)n];
            if (n > 0) Marshal.Copy(ids, a, 0, a.Length);
            return a;
        }

        /// <summary>The 1 kHz haptic force of instrument i; sample it from the device's thread.</summary>
        public Haptics StartHaptics(ulong i, DeviceLimits limits)
        {
            Native.Check(Native.fissure_haptics_start(handle, i, ref limits, out IntPtr h), "fissure_haptics_start");
            return new Haptics(h);
        }

        public void Dispose()
        {
            if (handle != IntPtr.Zero) { Native.fissure_free(handle); handle = IntPtr.Zero; }
        }
    }

    /// <summary>An instrument's haptic force between physics steps; safe to sample from one other thread.</summary>
    public sealed class Haptics : IDisposable
    {
        IntPtr handle;
        internal Haptics(IntPtr h) { handle = h; }

        /// <summary>The force and torque to render at simulated time t for the device at pose.</summary>
        public Wrench Sample(double t, Pose pose)
        {
            Native.Check(Native.fissure_haptics_sample(handle, t, ref pose, out Wrench w), "fissure_haptics_sample");
            return w;
        }

        public void Dispose()
        {
            if (handle != IntPtr.Zero) { Native.fissure_haptics_free(handle); handle = IntPtr.Zero; }
        }
    }

    /// <summary>Fissure (right-handed, z up) to Unity (left-handed, y up): swap y and z.</summary>
    public static class Frame
    {
        public static Vec3d ToUnityPosition(Vec3d p) => new Vec3d(p.X, p.Z, p.Y);

        /// <summary>Returns x, y, z, w in Unity's order (new Quaternion(x, y, z, w)).</summary>
        public static double[] ToUnityRotation(Quatd q) => new[] { -q.X, -q.Z, -q.Y, q.W };
    }
}
